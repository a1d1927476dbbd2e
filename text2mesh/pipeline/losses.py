"""The stylize loss: cosine similarity of view-averaged image embeddings to the target embeddings.

For one augmentation draw and one target t (a text or an image embedding):

    sim_term(t) = cos( mean over views of E(image_v), t )

with the three terms of the paper: ``full`` (global augmentation of the coloured render),
``local`` (local augmentation of the coloured render) and ``displ`` (local augmentation of the
gray render of the displaced geometry). The embeddings are averaged over the views *before* the
cosine (raw encoder outputs, as in the reference implementation), and

    loss = - sum over draws, targets of (sim_full + sim_local + sim_displ).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from text2mesh.errors import ConfigError

__all__ = ["Similarities", "view_averaged_similarity", "stylize_loss"]


@dataclass
class Similarities:
    """The loss and its terms (each term: mean over draws and targets, for reporting).

    Attributes:
        loss: scalar tensor, the value to minimise (differentiable).
        full: float, similarity of the globally augmented coloured renders.
        local: float, similarity of the locally augmented coloured renders.
        displ: float or None (term off), similarity of the locally augmented gray renders.
    """

    loss: torch.Tensor
    full: float
    local: float
    displ: float | None

    @property
    def mean(self) -> float:
        """Mean of the active terms: the run's "current similarity"."""
        terms = [t for t in (self.full, self.local, self.displ) if t is not None]
        return sum(terms) / len(terms)


def view_averaged_similarity(image_embeddings: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Cosine of the mean image embedding with each target.

    Args:
        image_embeddings: [..., N, D] float, one embedding per view (not normalized); leading
            dimensions (e.g. augmentation draws) are kept.
        targets: [T, D] float, the target embeddings (not normalized).

    Returns:
        [..., T] cosine similarities.
    """
    if image_embeddings.ndim < 2 or targets.ndim != 2 or image_embeddings.shape[-1] != targets.shape[-1]:
        raise ConfigError(
            f"similarity takes image embeddings [..., N, D] and targets [T, D], got "
            f"{tuple(image_embeddings.shape)} and {tuple(targets.shape)}"
        )
    mean = image_embeddings.mean(dim=-2)
    mean = mean / mean.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    targets = targets / targets.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return mean @ targets.T


def stylize_loss(
    full: torch.Tensor, local: torch.Tensor, displ: torch.Tensor | None, targets: torch.Tensor
) -> Similarities:
    """The paper's loss over all augmentation draws and targets.

    Args:
        full: [A, N, D] embeddings of A draws of the N globally augmented coloured renders.
        local: [A, N, D] embeddings of the locally augmented coloured renders.
        displ: [A, N, D] embeddings of the locally augmented gray renders, or None (term off).
        targets: [T, D] target embeddings (text and/or image).

    Returns:
        Similarities with ``loss = -sum(sim_full + sim_local + sim_displ)`` over draws and targets.
    """
    terms = [full, local] + ([displ] if displ is not None else [])
    if any(t.ndim != 3 or t.shape != full.shape for t in terms):
        raise ConfigError(f"loss terms must share one shape [A, N, D], got {[tuple(t.shape) for t in terms]}")
    sims = [view_averaged_similarity(t, targets) for t in terms]  # each [A, T]
    loss = -torch.stack([s.sum() for s in sims]).sum()
    values = [float(s.detach().mean()) for s in sims]
    return Similarities(loss=loss, full=values[0], local=values[1], displ=values[2] if displ is not None else None)
