"""Geometry of the style: vertices moved along their normals, and fitted back into the stylize frame.

The reference implementation re-normalizes the displaced mesh every iteration; :func:`frame_fit`
is that similarity, :func:`renormalize` applies it.
"""

from __future__ import annotations

import torch

from text2mesh.errors import ConfigError

__all__ = ["displace", "normal_component", "frame_fit", "renormalize"]


def displace(vertices: torch.Tensor, normals: torch.Tensor, displacement: torch.Tensor) -> torch.Tensor:
    """Move each vertex along its normal, or by its own offset (``--displacement free``).

    Args:
        vertices: [V, 3] float.
        normals: [V, 3] float, unit length.
        displacement: [V] float along the normals, or [V, 3] a free offset (the normals unused).

    Returns:
        [V, 3] ``vertices + displacement[:, None] * normals``, or ``vertices + displacement``.
    """
    free = displacement.shape == vertices.shape
    if vertices.shape != normals.shape or vertices.ndim != 2 or not (free or displacement.shape == vertices.shape[:1]):
        raise ConfigError(
            f"displace takes vertices [V, 3], normals [V, 3] and displacement [V] or [V, 3], got "
            f"{tuple(vertices.shape)}, {tuple(normals.shape)}, {tuple(displacement.shape)}"
        )
    return vertices + displacement if free else vertices + displacement[:, None] * normals


def normal_component(normals: torch.Tensor, displacement: torch.Tensor) -> torch.Tensor:
    """[V] the part of ``displacement`` ([V] or a free [V, 3]) along the unit ``normals`` [V, 3]: what a
    height map along the normal (a textured copy's displacement map) can carry."""
    return displacement if displacement.dim() == 1 else (displacement * normals).sum(dim=1)


def frame_fit(vertices: torch.Tensor, frame: str = "sphere") -> tuple[torch.Tensor, torch.Tensor]:
    """The similarity that fits ``vertices`` into the stylize frame: ``(v - center) / scale``.

    Args:
        vertices: [V, 3] float.
        frame: "sphere": the vertex mean and the largest distance from it (the unit sphere);
            "box": the bounding box's centre and its largest side (the unit box).

    Returns:
        (center [3], scale []) in the dtype and device of ``vertices``.
    """
    tiny = torch.finfo(vertices.dtype).tiny
    if frame == "box":
        low, high = vertices.min(dim=0).values, vertices.max(dim=0).values
        return (low + high) / 2, (high - low).max().clamp_min(tiny)
    center = vertices.mean(dim=0)
    return center, (vertices - center).norm(dim=1).max().clamp_min(tiny)


def renormalize(vertices: torch.Tensor, frame: str = "sphere") -> torch.Tensor:
    """Fit displaced vertices back into the stylize frame, differentiably (see :func:`frame_fit`).

    The reference implementation does this every iteration: without it an outward displacement
    grows the mesh out of the camera's view (the unit sphere just fills it) and is rewarded for it.

    Args:
        vertices: [V, 3] float.
        frame: "sphere" (the unit sphere about the vertex mean) or "box" (the unit box).

    Returns:
        [V, 3] float, same dtype and device.
    """
    center, scale = frame_fit(vertices, frame)
    return (vertices - center) / scale
