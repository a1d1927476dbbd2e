"""The UV-space rasterizer: which face, and where in it, each texel centre of a texture map lies.

A texture bake needs, for every texel of an ``S x S`` map, the point of the surface it stands for.
The layout's triangles are drawn in UV space (scaled to texels, texel ``(row, col)`` centred at
``(col + 0.5, row + 0.5)``): every texel centre of a face's box is tested against the face's
barycentrics in float64, and the texels inside keep the face and the barycentrics. Charts do not
overlap, so there is no depth test; a texel centre on an edge two faces share is inside both, and
either one's (equal up to rounding) point is the same point of the surface.

The (face, texel) candidates are expanded a budget at a time by the chunking the view rasterizer
uses too (:func:`~text2mesh.pipeline.render._chunks.candidate_chunks`), so memory stays bounded
for big maps and big triangles.
"""

from __future__ import annotations

import torch

from text2mesh.errors import ConfigError, MeshError
from text2mesh.pipeline.render._chunks import candidate_chunks

__all__ = ["uv_rasterize"]

_TEXEL_BUDGET = 1 << 22  # (face, texel) candidates tested at once


def uv_rasterize(uvs: torch.Tensor, faces: torch.Tensor, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The face and barycentrics at every texel centre of an ``S x S`` map.

    Args:
        uvs: ``[V, 2]`` float texture coordinates (glTF convention, in [0, 1]; row 0 of the map
            is ``v = 0``), on the CPU.
        faces: ``[F, 3]`` int64 indices into ``uvs``, on the CPU.
        size: ``S``, the side of the square map in texels.

    Returns:
        ``(face_ids [S * S] int64, -1 outside every chart; bary [S * S, 3] float64)``, texels in
        row-major order; the barycentrics weigh the face's corners in the order of ``faces`` (zeros
        outside every chart).

    Raises:
        MeshError: on malformed uvs or faces.
        ConfigError: on an invalid size.
    """
    _check_inputs(uvs, faces, size)
    points = uvs.to(torch.float64) * size
    corners = [points.index_select(0, faces[:, k]) for k in range(3)]
    low = torch.minimum(torch.minimum(corners[0], corners[1]), corners[2])
    high = torch.maximum(torch.maximum(corners[0], corners[1]), corners[2])
    first = torch.ceil(low - 0.5).clamp(0, size).long()  # the texel centres (index + 0.5) inside the box
    last = torch.floor(high - 0.5).clamp(-1, size - 1).long()
    extent = (last - first + 1).clamp(min=0)
    counts = extent[:, 0] * extent[:, 1]
    face_ids = torch.full((size * size,), -1, dtype=torch.int64)
    bary = torch.zeros(size * size, 3, dtype=torch.float64)
    area = _cross2(corners[1] - corners[0], corners[2] - corners[0])
    for owner, local in candidate_chunks(counts, _TEXEL_BUDGET):  # a budget of (face, texel) pairs at a time
        width = extent[owner, 0]
        row = torch.div(local, width, rounding_mode="floor")
        col = local - row * width
        row, col = row + first[owner, 1], col + first[owner, 0]
        centre = torch.stack([col.to(torch.float64) + 0.5, row.to(torch.float64) + 0.5], 1)
        a, b, c = (corner.index_select(0, owner) for corner in corners)
        twice = area.index_select(0, owner)
        weights = torch.stack([_cross2(b - centre, c - centre), _cross2(c - centre, a - centre),
                               _cross2(a - centre, b - centre)], 1) / twice[:, None]
        inside = (weights >= -1e-9).all(1) & (twice.abs() > 1e-18)
        texel = (row * size + col)[inside]
        face_ids[texel] = owner[inside]
        bary[texel] = weights[inside]
    return face_ids, bary


def _check_inputs(uvs, faces, size) -> None:
    """Raise unless ``uvs`` ``[V, 2]`` float, ``faces`` ``[F, 3]`` int64 into them and ``size`` >= 1 fit."""
    if not isinstance(uvs, torch.Tensor) or not uvs.is_floating_point() or uvs.dim() != 2 or uvs.shape[1] != 2:
        raise MeshError("uvs must be a floating-point torch tensor of shape [V, 2]")
    if not isinstance(faces, torch.Tensor) or faces.dtype != torch.int64 or faces.dim() != 2 or faces.shape[1] != 3:
        raise MeshError("faces must be an int64 torch tensor of shape [F, 3]")
    if uvs.device.type != "cpu" or faces.device.type != "cpu":
        raise MeshError("the UV rasterizer runs on the CPU; pass uvs and faces on the CPU")
    if faces.numel() and (faces.min() < 0 or faces.max() >= len(uvs)):
        raise MeshError(f"faces index UVs outside 0..{len(uvs) - 1}; fix the face list")
    if not torch.isfinite(uvs).all():
        raise MeshError("uvs contain NaN or infinite coordinates")
    if isinstance(size, bool) or not isinstance(size, int) or size < 1:
        raise ConfigError(f"the map size must be a positive integer number of texels, got {size!r}")


def _cross2(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """The z component of the cross product of ``[N, 2]`` vectors: ``[N]``."""
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
