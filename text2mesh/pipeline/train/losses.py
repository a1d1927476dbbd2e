"""The stylize loss: cosine similarity of view-averaged image embeddings to the target embeddings.

For one augmentation draw and one target t (a text or an image embedding):

    sim(draw, t) = cos( mean over views of E(image_v), t )

with the three terms of the paper: ``full`` (the coloured render, whole-image augmentation),
``local`` (the coloured render, cropped) and ``displ`` (gray renders of the displaced geometry
from their own views, cropped). Each term has its own number of draws (the reference's demos:
1, 4 and 4). The embeddings are averaged over the views *before* the cosine (raw encoder
outputs, as in the reference implementation), and

    loss = - sum over terms, their draws and their targets of sim(draw, t).

The local and displacement terms may compare with other targets than the full term (a separate
geometry prompt, the reference's ``normprompt``). A mesh target has one embedding per draw (the
mean embedding of its renders through that draw), and each draw is compared with its own:

    sim(draw, mesh) = cos( mean over views of E(image_v), mean over views of E(target_v) )
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from text2mesh.errors import ConfigError

__all__ = ["Similarities", "view_averaged_similarity", "draw_matched_similarity", "stylize_loss"]


@dataclass
class Similarities:
    """The loss and its terms (each term: mean over its draws and targets, for reporting).

    Attributes:
        loss: scalar tensor, the value to minimise (differentiable).
        full: float, similarity of the coloured renders, whole-image augmentation.
        local: float or None (term off), similarity of the cropped coloured renders.
        displ: float or None (term off), similarity of the cropped gray renders.
        per_target: the full term's similarity to each target (texts and images, then meshes).
    """

    loss: torch.Tensor
    full: float
    local: float | None
    displ: float | None
    per_target: tuple[float, ...] = ()

    @property
    def mean(self) -> float:
        """Mean of the active terms: the run's "current similarity"."""
        terms = [t for t in (self.full, self.local, self.displ) if t is not None]
        return sum(terms) / len(terms)


def _unit(vectors: torch.Tensor) -> torch.Tensor:
    return vectors / vectors.norm(dim=-1, keepdim=True).clamp_min(1e-12)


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
    return _unit(image_embeddings.mean(dim=-2)) @ _unit(targets).T


def draw_matched_similarity(image_embeddings: torch.Tensor, draw_targets: torch.Tensor) -> torch.Tensor:
    """Cosine of each draw's mean image embedding with that draw's own targets (mesh targets).

    Args:
        image_embeddings: [A, N, D] float, A draws of N views.
        draw_targets: [A, M, D] float, M targets per draw.

    Returns:
        [A, M] cosine similarities.
    """
    if (image_embeddings.ndim != 3 or draw_targets.ndim != 3 or draw_targets.shape[0] != image_embeddings.shape[0]
            or draw_targets.shape[-1] != image_embeddings.shape[-1]):
        raise ConfigError(f"per-draw similarity takes image embeddings [A, N, D] and targets [A, M, D], got "
                          f"{tuple(image_embeddings.shape)} and {tuple(draw_targets.shape)}")
    return torch.einsum("ad,amd->am", _unit(image_embeddings.mean(dim=1)), _unit(draw_targets))


def stylize_loss(full: torch.Tensor, local: torch.Tensor | None, displ: torch.Tensor | None,
                 targets: torch.Tensor, geometry_targets: torch.Tensor | None = None,
                 mesh_targets: dict[str, torch.Tensor] | None = None) -> Similarities:
    """The paper's loss over all terms, draws and targets.

    Args:
        full: [A, N, D] embeddings of A draws of the N coloured renders (whole image).
        local: [L, N, D] embeddings of the cropped coloured renders, or None (term off).
        displ: [G, N, D] embeddings of the cropped gray renders, or None (term off).
        targets: [T, D] target embeddings of the full term (text and/or image).
        geometry_targets: [T', D] target embeddings of the local and displacement terms;
            None: ``targets``.
        mesh_targets: term name ("full", "local", "displ") -> [draws, M, D] embeddings of the
            M target meshes for each of the term's draws (every active term, or None/empty).

    Returns:
        Similarities with ``loss = -(sum sim_full + sum sim_local + sum sim_displ)`` over each
        term's draws and targets.
    """
    geometry_targets = targets if geometry_targets is None else geometry_targets
    terms = [(full, targets), (local, geometry_targets), (displ, geometry_targets)]
    active = [t for t, _ in terms if t is not None]
    if any(t.ndim != 3 or t.shape[1:] != full.shape[1:] or t.shape[0] == 0 for t in active):
        raise ConfigError(f"loss terms must be [draws, N, D] with one N and D, got {[tuple(t.shape) for t in active]}")
    mesh_targets = mesh_targets or {}
    sims = []
    for name, (embeddings, goal) in zip(("full", "local", "displ"), terms):
        if embeddings is None:
            sims.append(None)
            continue
        sim = view_averaged_similarity(embeddings, goal)  # [draws, T]
        if name in mesh_targets:
            sim = torch.cat([sim, draw_matched_similarity(embeddings, mesh_targets[name])], dim=-1)
        sims.append(sim)
    if any(s.shape[-1] == 0 for s in sims if s is not None):
        raise ConfigError("the loss has no target: give a text, image or mesh target")
    loss = -torch.stack([s.sum() for s in sims if s is not None]).sum()
    values = [None if s is None else float(s.detach().mean()) for s in sims]
    per_target = tuple(float(v) for v in sims[0].detach().mean(dim=0))
    return Similarities(loss=loss, full=values[0], local=values[1], displ=values[2], per_target=per_target)
