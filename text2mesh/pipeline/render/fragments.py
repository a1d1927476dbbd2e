"""Fragments, the rasterizer's typed result, and the per-pixel geometry it is made of.

Per-pixel quantities are planar: a vector is a tuple of three ``[N]`` tensors (x, y, z), one per
coordinate, over the ``N`` foreground pixels. Each coordinate is then contiguous, and autograd sees
one node per arithmetic operation, with none of the select and stack round trips that ``[3, N]`` or
``[N, 3]`` layouts cost on CPU.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from text2mesh.pipeline.render.cameras import Cameras

__all__ = ["Fragments", "PixelGeometry", "Vector", "cross", "dot", "mix", "pixel_views", "pixel_directions",
           "planar_faces", "pixel_corner_ids", "visible_triangles", "ray_hits", "fragment_corner_ids", "pixel_bary",
           "corner_values"]

Vector = tuple[torch.Tensor, torch.Tensor, torch.Tensor]


@dataclass
class PixelGeometry:
    """The visible face at each of ``N`` foreground pixels, in view space (planar ``[N]`` coordinates).

    Attributes:
        corner: corner 0 of the face; edges: corner 1 minus corner 0 and corner 2 minus corner 0.
        bary: the three perspective-correct barycentric coordinates of the pixel centre.
        depth: ``[N]`` view-space depth of the hit point.
        corner_ids: the face's three vertex indices, ``[N]`` int64 each.
        batch: ``[N]`` int64, the view of each pixel.
    """

    corner: Vector
    edges: tuple[Vector, Vector]
    bary: Vector
    depth: torch.Tensor | None
    corner_ids: tuple[torch.Tensor, torch.Tensor, torch.Tensor]
    batch: torch.Tensor


class Fragments:
    """What the rasterizer saw at every pixel of ``B`` square ``S x S`` images.

    Attributes:
        face_ids: ``[B, S, S]`` int64, index of the visible face, -1 for background.
        depth: ``[B, S, S]`` float, view-space depth (distance along the optical axis) of the
            visible surface, 0 for background; differentiable w.r.t. the vertices.
        bary: ``[B, S, S, 3]`` float, perspective-correct barycentric coordinates of the pixel
            centre in the visible face (zeros for background); differentiable w.r.t. the vertices.
        mask: ``[B, S, S]`` bool, True where a face is visible.
        foreground_pixels: ``[N]`` int64, flat indices (``b * S * S + row * S + col``) of the
            foreground pixels, in increasing order.
        foreground_bary: ``[N, 3]`` float, ``bary`` at those pixels (the tensor ``bary`` was made
            from, so gradients through either reach the vertices).

    The dense ``depth`` and ``bary`` (and ``foreground_bary``) are assembled on first use from the
    per-pixel geometry: shading needs only the latter, so a training render never pays for them.
    """

    def __init__(self, face_ids: torch.Tensor, mask: torch.Tensor, foreground_pixels: torch.Tensor, *,
                 depth: torch.Tensor | None = None, bary: torch.Tensor | None = None,
                 foreground_bary: torch.Tensor | None = None, geometry: PixelGeometry | None = None,
                 source: torch.Tensor | None = None, source_faces: torch.Tensor | None = None):
        if geometry is None and (depth is None or bary is None or foreground_bary is None):
            raise ValueError("Fragments need either the dense depth and barycentrics or the pixel geometry")
        self.face_ids, self.mask, self.foreground_pixels = face_ids, mask, foreground_pixels
        self._depth, self._bary, self._foreground_bary = depth, bary, foreground_bary
        # The vertices tensor rasterized and the per-pixel geometry made from it, so that shading
        # the same tensor reuses them and their autograd graph instead of gathering them again;
        # ``_shading`` keeps what a first shading computed for a second one of the same render.
        self._geometry, self._source, self._shading = geometry, source, {}
        # What rasterize checked (the tensors and the vertices' version), so that shading them
        # again skips check_mesh: its min, max and isfinite scans cost ~1.6 ms at 200k faces.
        self._checked = None if source is None or source_faces is None else (source, source_faces, source._version)

    @property
    def image_size(self) -> int:
        return self.face_ids.shape[-1]

    def geometry_of(self, vertices: torch.Tensor) -> PixelGeometry | None:
        """The per-pixel geometry made while rasterizing this very ``vertices`` tensor (None for another)."""
        return self._geometry if self._source is vertices else None

    def checked(self, vertices: torch.Tensor, faces: torch.Tensor) -> bool:
        """Whether rasterize already checked these very tensors, the vertices unchanged since."""
        return (self._checked is not None and self._checked[0] is vertices and self._checked[1] is faces
                and self._checked[2] == vertices._version)

    @property
    def shading_cache(self) -> dict:
        """What a first shading of this render computed for a second one (the light, the channel indices)."""
        return self._shading

    @property
    def foreground_bary(self) -> torch.Tensor:
        if self._foreground_bary is None:
            self._foreground_bary = torch.stack(self._geometry.bary, 1)
        return self._foreground_bary

    @property
    def bary(self) -> torch.Tensor:
        if self._bary is None:
            values = self.foreground_bary
            dense = torch.zeros(self.face_ids.numel(), 3, dtype=values.dtype, device=values.device)
            self._bary = dense.index_copy(0, self.foreground_pixels, values).view(*self.face_ids.shape, 3)
        return self._bary

    @property
    def depth(self) -> torch.Tensor:
        if self._depth is None:
            values = self._geometry.depth
            dense = torch.zeros(self.face_ids.numel(), dtype=values.dtype, device=values.device)
            self._depth = dense.scatter(0, self.foreground_pixels, values).view(self.face_ids.shape)
        return self._depth

    def __repr__(self) -> str:
        views, size = self.face_ids.shape[0], self.image_size
        return f"Fragments({views} views of {size}x{size}, {len(self.foreground_pixels)} foreground pixels)"


def cross(a: Vector, b: Vector) -> Vector:
    """Cross product of planar vectors (tuples of three ``[N]`` tensors)."""
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


def dot(a: Vector, b: Vector) -> torch.Tensor:
    """Dot product of planar vectors: ``[N]``."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def mix(weights: Vector, values: Vector) -> torch.Tensor:
    """``sum_k weights[k][:, None] * values[k]``: barycentric ``[N]`` weights of ``[N, C]`` corner values."""
    return weights[0][:, None] * values[0] + weights[1][:, None] * values[1] + weights[2][:, None] * values[2]


def pixel_views(pixels: torch.Tensor, size: int, views: int) -> torch.Tensor:
    """The view ``[N]`` int64 of each sorted flat pixel index (no integer division: slow on CPU)."""
    bounds = torch.arange(views + 1, device=pixels.device) * (size * size)
    counts = torch.diff(torch.searchsorted(pixels, bounds))
    return torch.repeat_interleave(torch.arange(views, device=pixels.device), counts, output_size=len(pixels))


def pixel_directions(pixels: torch.Tensor, batch: torch.Tensor, size: int, tan_half: torch.Tensor, dtype) -> Vector:
    """View-space rays (z = -1) through the centres of flat pixel indices ``[N]`` of views ``batch``."""
    rest = (pixels - batch * (size * size)).to(torch.float64)
    # Row and column by float division: exact, since half a pixel of margin dwarfs the rounding.
    row = ((rest + 0.5) * (1.0 / size)).floor_()
    col = rest - row * size
    t = tan_half.to(dtype).index_select(0, batch)
    x = (col.to(dtype) + 0.5).mul_(2.0 / size).sub_(1).mul_(t)
    y = (row.to(dtype) + 0.5).mul_(-2.0 / size).add_(1).mul_(t)
    return x, y, torch.full_like(x, -1.0)


def visible_triangles(vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras, corner_ids,
                      batch: torch.Tensor) -> tuple[Vector, Vector, Vector]:
    """View-space corners of the face seen at each foreground pixel.

    The vertices are moved into every view's space first (``B x V`` points, one matrix product)
    and the pixels' corners gathered from there: fewer operations per pixel than transforming
    each pixel's corners, with the same gradient.

    Args:
        vertices: ``[V, 3]`` or ``[B, V, 3]`` world-space positions.
        corner_ids: three ``[N]`` int64, the vertices of the face seen at each foreground pixel.
        batch: ``[N]`` int64, the view of each pixel.

    Returns:
        Three corners, each a planar vector of ``[N]`` coordinates in the vertices' dtype.
    """
    views, count = len(cameras), vertices.shape[-2]
    matrix = cameras.world_to_view.to(vertices.dtype)
    # [B, 3, V]: each view's rotation applied to its vertices, plus its translation.
    moved = torch.matmul(matrix[:, :3, :3], vertices.transpose(-1, -2)) + matrix[:, :3, 3:]
    table = moved.permute(1, 0, 2).reshape(3, views * count)  # planar, view-major
    offset = batch * count
    return tuple(table.index_select(1, ids + offset).unbind(0) for ids in corner_ids)


def planar_faces(faces: torch.Tensor) -> torch.Tensor:
    """``faces.T`` ``[3, F]``, contiguous: a row of vertex indices per corner.

    Stacking the unbound columns is the same copy as ``faces.T.contiguous()``, about 5 times faster
    on CPU (0.5 against 2.8 ms for 200k faces).
    """
    return torch.stack(faces.unbind(1))


def pixel_corner_ids(faces: torch.Tensor, face_ids: torch.Tensor, planar: torch.Tensor | None = None,
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The three vertex indices ``[N]`` each of the faces ``face_ids`` ``[N]`` (planar gathers are fast).

    ``planar``: :func:`planar_faces` of ``faces`` where the caller has it already.
    """
    planar = planar_faces(faces) if planar is None else planar
    return tuple(column.index_select(0, face_ids) for column in planar)


def ray_hits(corners, direction: Vector) -> tuple[Vector, Vector, Vector, torch.Tensor]:
    """Where rays from the origin meet the planes of the visible faces.

    Moller-Trumbore on edge vectors relative to corner 0: well conditioned even for tiny faces
    (triple products of the corners themselves would cancel most digits). With ``d_z = -1`` the
    ray parameter is the view-space depth.

    Args:
        corners: three planar view-space corners; direction: planar rays.

    Returns:
        ``(corner 0, edge 1, edge 2, barycentrics)`` as planar vectors and the depth ``[N]``.
    """
    v0, v1, v2 = corners
    e1 = (v1[0] - v0[0], v1[1] - v0[1], v1[2] - v0[2])
    e2 = (v2[0] - v0[0], v2[1] - v0[1], v2[2] - v0[2])
    h = cross(direction, e2)
    inverse = 1 / dot(e1, h)
    s = (-v0[0], -v0[1], -v0[2])
    q = cross(s, e1)
    u = dot(s, h) * inverse
    v = dot(direction, q) * inverse
    depth = dot(e2, q) * inverse
    return v0, e1, e2, (1 - u - v, u, v), depth


def fragment_corner_ids(fragments: Fragments, faces: torch.Tensor):
    """``(corner_ids, batch)``: the visible face's three vertex indices and the view, ``[N]`` int64 each."""
    if fragments._geometry is not None:
        return fragments._geometry.corner_ids, fragments._geometry.batch
    pixels = fragments.foreground_pixels
    visible = fragments.face_ids.reshape(-1).index_select(0, pixels)
    return pixel_corner_ids(faces, visible), pixel_views(pixels, fragments.image_size, fragments.face_ids.shape[0])


def pixel_bary(fragments: Fragments, dtype) -> Vector:
    """The foreground pixels' three barycentric coordinates ``[N]`` in ``dtype``."""
    if fragments._geometry is not None:
        return tuple(weight.to(dtype) for weight in fragments._geometry.bary)
    return fragments.foreground_bary.to(dtype).unbind(1)


def corner_values(values: torch.Tensor, fragments: Fragments, faces: torch.Tensor) -> Vector:
    """Per-vertex ``values`` ``[V, C]`` or ``[B, V, C]`` at the visible face's three corners: ``[N, C]`` each."""
    corner_ids, batch = fragment_corner_ids(fragments, faces)
    table = values.reshape(-1, values.shape[-1])
    if values.dim() == 3:
        offset = batch * values.shape[1]
        return tuple(table.index_select(0, ids + offset) for ids in corner_ids)
    return tuple(table.index_select(0, ids) for ids in corner_ids)
