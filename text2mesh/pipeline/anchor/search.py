"""Automatic anchor-view search: the view of a mesh that best matches a prompt.

Candidate cameras are spread uniformly over a band of the view sphere (a Fibonacci lattice),
the mesh is rendered from each by Open3D raycasting (no display, no gradients) at the encoder's
input size, and the ONNX export of the encoder scores every render against the prompt. The
chosen view becomes the centre around which the stylize loop samples its training views, so the
candidates are ranked by the Gaussian-weighted mean score of their neighbourhood on the view
sphere (``AnchorConfig.smoothing``, by default the loop's own 45-degree spread): a render that
shows only the edge of a pattern scores about as well as one facing it, and the single best view
(the paper's choice, ``smoothing=0``) can then land anywhere on the side that shows it.

The cameras are the same :func:`text2mesh.pipeline.render.cameras.look_at_cameras` the torch rasterizer
uses (distance 2, vertical field of view pi/3, +y up, azimuth 0 on +x), so an anchor found here is
the view the stylize loop trains around.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import torch

from text2mesh.encoders import onnx_scorer_for
from text2mesh.errors import ConfigError, MeshError
from text2mesh.io.colors import colors_as_float
from text2mesh.pipeline.render.cameras import cameras_from_degrees
from text2mesh.pipeline.render.raycast import raycast_render
from text2mesh.pipeline.settings.stylize import AnchorConfig

if TYPE_CHECKING:
    from text2mesh.encoders import Encoder, OnnxScorer
    from text2mesh.io import Mesh
    from text2mesh.pipeline.render.cameras import Cameras

__all__ = ["AnchorConfig", "ViewScore", "AnchorResult", "candidate_views", "candidate_cameras", "search_anchor",
           "FLAT_SPREAD", "flat_warning"]

# Golden angle in degrees: successive lattice points turn by it, so no two share a meridian.
_GOLDEN_ANGLE_DEG = 180.0 * (3.0 - math.sqrt(5.0))

# A view whose render covers fewer pixels than this fraction shows (almost) nothing of the mesh.
_MIN_COVERAGE = 1e-3


FLAT_SPREAD = 0.01
"""Neighbourhood scores within this much of each other (cosine similarity) count as flat. Set by the
demo encoder, for which a plain gray sphere spreads 0.009 and a coloured striped one far more; it
has not been checked against real CLIP scores, which spread less between views."""


class ViewScore(NamedTuple):
    """One scored candidate view.

    Attributes:
        azimuth, elevation: the camera's angles in degrees.
        score: cosine similarity of this view's render with the prompt.
        neighbourhood: the Gaussian-weighted mean score of the candidates around this one (see
            ``AnchorConfig.smoothing``); candidates are ranked by it. Equals ``score`` without smoothing.
    """

    azimuth: float
    elevation: float
    score: float
    neighbourhood: float


@dataclasses.dataclass
class AnchorResult:
    """The chosen anchor view and every candidate's score.

    Attributes:
        azimuth: the chosen view's azimuth in degrees, in [0, 360).
        elevation: the chosen view's elevation in degrees.
        score: the chosen view's own cosine similarity with the prompt.
        candidates: every candidate that sees the mesh, best neighbourhood score first (ties keep
            lattice order); the chosen view is among them (the first, unless the scores are flat).
        spread: best minus worst neighbourhood score (the ranked quantity: single views are noisier).
        flat: the spread is below :data:`FLAT_SPREAD`: no view matches the prompt better than the
            others, so the choice says little; the chosen view is then the best at or above the horizon.
    """

    azimuth: float
    elevation: float
    score: float
    candidates: list[ViewScore]
    spread: float = 0.0
    flat: bool = False

    def top(self, k: int) -> list[ViewScore]:
        """The ``k`` best candidates (fewer when there are fewer)."""
        if k < 0:
            raise ConfigError(f"the number of top views must be non-negative, got {k}")
        return self.candidates[:k]

    def to_json(self, k: int) -> dict:
        """``{"azimuth", "elevation", "score", "top": [{"azimuth", "elevation", "score", "neighbourhood"}, ...]}``."""
        return {
            "azimuth": self.azimuth,
            "elevation": self.elevation,
            "score": self.score,
            "spread": self.spread,
            "flat": self.flat,
            "top": [view._asdict() for view in self.top(k)],
        }


def candidate_views(n_views: int, elevation_band: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Directions spread uniformly (equal area each) over a band of the unit sphere.

    A Fibonacci lattice: the sine of the elevation steps uniformly through the band (equal-area
    rings) while the azimuth turns by the golden angle from one point to the next.

    Args:
        n_views: number of directions, at least 1.
        elevation_band: (low, high) elevation in degrees, -90 <= low <= high <= 90.

    Returns:
        (azimuth, elevation): two float64 arrays of shape [n_views], in degrees; azimuth in [0, 360).
    """
    config = AnchorConfig(n_views=n_views, elevation_band=elevation_band)
    low, high = (math.radians(x) for x in config.elevation_band)
    heights = math.sin(low) + (np.arange(n_views) + 0.5) / n_views * (math.sin(high) - math.sin(low))
    elevation = np.degrees(np.arcsin(np.clip(heights, -1.0, 1.0)))
    azimuth = np.mod(np.arange(n_views) * _GOLDEN_ANGLE_DEG, 360.0)
    return azimuth, elevation


def candidate_cameras(azimuth: np.ndarray, elevation: np.ndarray) -> Cameras:
    """The stylize loop's cameras looking at the origin from the given directions.

    Args:
        azimuth: [N] float, degrees (0 on +x).
        elevation: [N] float, degrees (+y up).

    Returns:
        Cameras for a batch of N views (CPU).
    """
    return cameras_from_degrees(azimuth, elevation)


def search_anchor(
    mesh: Mesh,
    prompt: str,
    encoder: Encoder,
    config: AnchorConfig | None = None,
    *,
    colors: np.ndarray | None = None,
    scorer: OnnxScorer | None = None,
) -> AnchorResult:
    """Render the mesh from every candidate view and return the one whose neighbourhood scores best.

    Args:
        mesh: the (normalized) mesh; vertices [V, 3] float32, faces [F, 3] int64.
        prompt: the text prompt, non-empty.
        encoder: the encoder whose ONNX export scores the renders; renders are made at its
            ``image_size``.
        config: candidate count, elevation band, smoothing, batch size, quantized scoring (None:
            the defaults of :class:`AnchorConfig`).
        colors: optional [V, 3] vertex colours in [0, 1] (float) or uint8; None renders plain gray.
        scorer: an already open scorer of ``encoder``'s export (saves reopening it when searching
            repeatedly); None opens ``onnx_scorer_for(encoder)``, exporting on first use.

    Returns:
        The chosen view and all visible candidates, ranked by neighbourhood score.

    Raises:
        ConfigError: an empty prompt.
        MeshError: the mesh has no faces, colours of the wrong shape, or no candidate view sees it.
    """
    if not isinstance(prompt, str) or not prompt.strip():
        raise ConfigError("the prompt is empty: give a text describing the wanted style")
    config = AnchorConfig() if config is None else config
    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float32)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0:
        raise MeshError("the mesh has no faces, so no view can see it")
    colors = None if colors is None else colors_as_float(colors, len(vertices))
    if scorer is not None and scorer.identity != encoder.identity:
        raise ConfigError("the scorer was exported from other weights than the encoder; pass the encoder's own")
    azimuth, elevation = candidate_views(config.n_views, config.elevation_band)

    scores = np.full(config.n_views, -np.inf)
    visible = np.zeros(config.n_views, dtype=bool)
    for start in range(0, config.n_views, config.views_per_batch):
        batch = slice(start, start + config.views_per_batch)
        cameras = candidate_cameras(azimuth[batch], elevation[batch])
        rendered = raycast_render(vertices, faces, cameras, encoder.image_size, colors=colors)
        coverage = rendered.mask.reshape(len(rendered.mask), -1).float().mean(dim=1).numpy()
        seen = coverage >= _MIN_COVERAGE
        visible[batch] = seen
        if not seen.any():
            continue
        if scorer is None:  # opened only once there is something to score (it may export first)
            scorer = onnx_scorer_for(encoder, quantized=config.quantized)
        images = rendered.image[torch.from_numpy(seen)].permute(0, 3, 1, 2).contiguous().numpy()
        batch_scores = np.asarray(scorer.score(images, [prompt]), dtype=np.float64)[:, 0]
        scores[np.arange(config.n_views)[batch][seen]] = batch_scores

    if not visible.any():
        raise MeshError(
            f"no candidate view sees the mesh ({config.n_views} views): it is degenerate "
            "(flat, empty or of zero area); repair it or give a mesh with visible surface"
        )
    seen = np.flatnonzero(visible)
    directions = candidate_cameras(azimuth[seen], elevation[seen]).eye.double().numpy()
    neighbourhood = np.full(config.n_views, -np.inf)
    neighbourhood[seen] = _smoothed(directions, scores[seen], config.smoothing)
    order = [int(i) for i in np.argsort(-neighbourhood, kind="stable") if visible[i]]
    candidates = [
        ViewScore(float(azimuth[i]), float(elevation[i]), float(scores[i]), float(neighbourhood[i])) for i in order
    ]
    spread = float(neighbourhood[seen].max() - neighbourhood[seen].min())
    flat = spread < FLAT_SPREAD
    best = candidates[0]
    if flat:  # nothing to choose by: a view from below (the underside of a vase or a sofa) shows the least
        best = next((view for view in candidates if view.elevation >= 0), best)
    return AnchorResult(best.azimuth, best.elevation, best.score, candidates, spread, flat)


def _smoothed(directions: np.ndarray, scores: np.ndarray, sigma_deg: float) -> np.ndarray:
    """Gaussian-weighted mean of ``scores`` [N] over the sphere around each direction [N, 3].

    The weight of a neighbour is exp(-angle^2 / (2 sigma^2)) with the angle between the two view
    directions; sigma 0 returns the scores unchanged.
    """
    if sigma_deg == 0.0:
        return scores.copy()
    unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    angles = np.degrees(np.arccos(np.clip(unit @ unit.T, -1.0, 1.0)))
    weights = np.exp(-0.5 * (angles / sigma_deg) ** 2)
    return weights @ scores / weights.sum(axis=1)


def flat_warning(result: AnchorResult, advice: str = "give the view you want with --anchor AZIM ELEV") -> str:
    """The warning for a search whose scores were flat (see :attr:`AnchorResult.flat`), ending in ``advice``."""
    return (f"the anchor search's scores are nearly flat (best and worst neighbourhood {result.spread:.4f} apart): no "
            f"view matches the prompt better than another, so the chosen one (azimuth {result.azimuth:.1f}, "
            f"elevation {result.elevation:.1f}, the best at or above the horizon) says little; {advice}")
