"""A differentiable triangle rasterizer in plain torch (CPU and CUDA, same code).

Rasterize-then-interpolate: visibility is decided discretely (a z-buffer over pixel centres, no
autograd), then the barycentric coordinates of the visible face at every foreground pixel are
recomputed differentiably from the vertex positions, so gradients reach vertex positions and any
per-vertex attribute interpolated with them.

The cost grows with the pixels the faces cover, not with faces x pixels: every face enumerates
only the pixel centres inside its screen bounding box, the (face, pixel) candidates are tested
with edge functions and the nearest one per pixel wins through a ``scatter_reduce`` minimum over
an int64 key ``(float32 depth bits << 32) | face id`` (positive float32 values order like their
bit patterns). Those edge functions live in screen space; a shared edge gives bitwise opposite
values in its two faces, so a closed mesh leaves no cracks.

The differentiable barycentrics are those of the point where the view-space ray through the pixel
centre meets the plane of the visible face (perspective-correct by construction).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from text2mesh.errors import ConfigError, MeshError
from text2mesh.pipeline.cameras import Cameras

__all__ = ["Fragments", "rasterize", "interpolate"]

# Faces with a vertex closer to the camera plane than this (view-space depth) are not drawn.
NEAR_PLANE = 1e-3
# Upper bound on (face, pixel) candidates tested at once; bounds memory for big triangles.
CANDIDATE_BUDGET = 1 << 22
# Upper bound on faces set up at once (per view); bounds memory for big meshes.
FACE_BUDGET = 1 << 20
_EMPTY = torch.iinfo(torch.int64).max
_ID_MASK = 0xFFFFFFFF


@dataclass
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
    """

    face_ids: torch.Tensor
    depth: torch.Tensor
    bary: torch.Tensor
    mask: torch.Tensor
    foreground_pixels: torch.Tensor = field(repr=False)
    foreground_bary: torch.Tensor = field(repr=False)
    # The vertices tensor rasterized and its visible view-space corners [3, 3, N], so that shading
    # the same tensor reuses them (and their autograd graph) instead of gathering them again.
    _source: torch.Tensor | None = field(default=None, repr=False, compare=False)
    _corners: torch.Tensor | None = field(default=None, repr=False, compare=False)

    @property
    def image_size(self) -> int:
        return self.face_ids.shape[-1]


def check_mesh(vertices: torch.Tensor, faces: torch.Tensor, views: int) -> None:
    """Raise MeshError unless ``vertices`` ``[V,3]``/``[views,V,3]`` and ``faces`` ``[F,3]`` int64 fit."""
    if not isinstance(vertices, torch.Tensor) or not vertices.is_floating_point():
        raise MeshError("vertices must be a floating-point torch tensor of shape [V, 3] or [B, V, 3]")
    if vertices.dim() not in (2, 3) or vertices.shape[-1] != 3:
        raise MeshError(f"vertices must have shape [V, 3] or [B, V, 3], got {list(vertices.shape)}")
    if vertices.dim() == 3 and vertices.shape[0] != views:
        raise MeshError(f"vertices are batched for {vertices.shape[0]} views but there are {views} cameras")
    if not isinstance(faces, torch.Tensor) or faces.dtype != torch.int64 or faces.dim() != 2 or faces.shape[1] != 3:
        raise MeshError("faces must be an int64 torch tensor of shape [F, 3]")
    if faces.device != vertices.device:
        raise MeshError(f"faces are on {faces.device} but vertices on {vertices.device}; move both to one device")
    if faces.numel() and (faces.min() < 0 or faces.max() >= vertices.shape[-2]):
        raise MeshError(f"faces index vertices outside 0..{vertices.shape[-2] - 1}; fix the face list")
    if not torch.isfinite(vertices).all():
        raise MeshError("vertices contain NaN or infinite coordinates")


def gather_rows(table: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """``table[index]`` for an integer ``index`` of any shape; index_select is much faster on CPU."""
    return table.index_select(0, index.reshape(-1)).view(*index.shape, *table.shape[1:])


def _check_image_size(image_size) -> None:
    if isinstance(image_size, bool) or not isinstance(image_size, int) or not 1 <= image_size <= 8192:
        raise ConfigError(f"image size must be an integer number of pixels in 1..8192, got {image_size!r}")


def cross(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Cross product of planar vectors: ``[3, N]`` x ``[3, N]`` -> ``[3, N]`` (rows x, y, z)."""
    return torch.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _project_vertices(view: torch.Tensor, tan_half: torch.Tensor, size: int):
    """Per-vertex screen data for the z-buffer.

    Screen coordinates are in pixels with the origin at the image centre, x right and y down,
    so pixel ``(row, col)`` has its centre at ``(col + 0.5 - S / 2, row + 0.5 - S / 2)``.

    Returns:
        ``screen [B, 3, V]`` float32 (rows x, y, inverse depth), ``spans [B, V, 4]`` int16 (first
        column, first row, minus last column, minus last row whose pixel centre a face with this
        corner could reach, clipped to the image: the lane-wise minimum over a face's corners is
        its pixel box), ``in_front [B, V]`` bool (beyond the near plane).
    """
    depth = -view[..., 2]
    in_front = depth > NEAR_PLANE
    inverse = 1 / depth.clamp(min=NEAR_PLANE)
    scaled = inverse * ((size / 2) / tan_half)[:, None]
    x, y = view[..., 0] * scaled, view[..., 1].neg() * scaled
    half, slack = size / 2 - 0.5, 1e-3  # the exact edge test decides; the box only has to contain the hits
    # ceil(x + h - slack) for the first column and row; ceil(-x - h - slack) = -floor(x + h + slack) for the last.
    spans = torch.stack([torch.ceil(x + (half - slack)).clamp_(0, size).to(torch.int16),
                         torch.ceil(y + (half - slack)).clamp_(0, size).to(torch.int16),
                         torch.ceil(x.neg() - (half + slack)).clamp_(1 - size, 1).to(torch.int16),
                         torch.ceil(y.neg() - (half + slack)).clamp_(1 - size, 1).to(torch.int16)], -1)
    return torch.stack([x, y, inverse], 1), spans, in_front


def _setup_faces(screen: torch.Tensor, spans: torch.Tensor, in_front: torch.Tensor | None, corners: torch.Tensor,
                 cull_backfaces: bool):
    """Edge functions and pixel boxes of one view's faces that can cover a pixel centre.

    Args:
        screen, spans: ``[3, V]`` and ``[V, 4]`` of one view (:func:`_project_vertices`).
        in_front: ``[V]`` bool, or None when every vertex is beyond the near plane.
        corners: ``[3, K]`` int64 corner vertex indices of the faces (a column per face).

    Returns:
        ``(kept [K'] indices into the K faces, coefficients [14, K'] float, boxes [K', 4] int32)``.
        With pixel centre ``p``, ``w_i = A_i p_x + B_i p_y + C_i`` (coefficients ``A0..2, B0..2,
        C0..2``) are the edge functions scaled to be >= 0 inside and to sum to 1 (screen-space
        barycentrics); ``D_x p_x + D_y p_y + D_c`` (the next three) is the perspective-correct
        inverse depth; the last two are the box's first column and row. Boxes are
        ``(col0, row0, ncols, nrows)``, ``ncols = 0`` for unusable (degenerate or culled) faces.
    """
    # Integer boxes first, on every face. Each vertex's four int16 spans travel as one int64
    # (index_select on a flat int64 table: advanced indexing is much slower on CPU).
    packed = spans.view(torch.int64).view(-1)
    s0, s1, s2 = (packed.index_select(0, c).view(torch.int16).view(-1, 4) for c in corners)
    bounds = torch.minimum(torch.minimum(s0, s1), s2)  # (col0, row0, -col1, -row1)
    col0, row0, col1, row1 = bounds[:, 0], bounds[:, 1], -bounds[:, 2], -bounds[:, 3]
    valid = (bounds[:, 0] + bounds[:, 2] <= 0) & (bounds[:, 1] + bounds[:, 3] <= 0)
    if in_front is not None:
        valid &= in_front.index_select(0, corners[0]) & in_front.index_select(0, corners[1])
        valid &= in_front.index_select(0, corners[2])
    kept = valid.nonzero().squeeze(1)
    col0, row0 = col0.index_select(0, kept).int(), row0.index_select(0, kept).int()
    box = torch.stack([col0, row0, col1.index_select(0, kept) - col0 + 1, row1.index_select(0, kept) - row0 + 1], 1)
    # Edge functions only for the faces that can hit a pixel centre, one contiguous row per
    # quantity (columns of narrow row-major tables are slow to compute with on CPU).
    (x0, y0, inverse0), (x1, y1, inverse1), (x2, y2, inverse2) = (
        screen.index_select(1, c.index_select(0, kept)) for c in corners)
    # w_i(p) = (x_j - p_x)(y_k - p_y) - (y_j - p_y)(x_k - p_x); swapping j and k negates every
    # coefficient bitwise, so a pixel centre on a shared edge is inside at least one of the faces.
    c0, c1, c2 = x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0
    area = c0 + c1 + c2  # twice the signed screen area; negative for faces seen from their CCW side
    usable = area != 0
    if cull_backfaces:
        usable &= area < 0
    scale = torch.where(area < 0, -1.0, 1.0) / area.abs().clamp(min=1e-30)
    edges = torch.stack([y1 - y2, y2 - y0, y0 - y1, x2 - x1, x0 - x2, x1 - x0, c0, c1, c2]) * scale
    # Interpolate inverse depths relative to corner 0 (the barycentrics sum to 1): tiny faces far
    # from the image centre would otherwise cancel most of their float32 digits.
    delta1, delta2 = inverse1 - inverse0, inverse2 - inverse0
    coefficients = torch.cat([edges, torch.stack([
        edges[1] * delta1 + edges[2] * delta2, edges[4] * delta1 + edges[5] * delta2,
        edges[7] * delta1 + edges[8] * delta2 + inverse0, box[:, 0].to(edges.dtype), box[:, 1].to(edges.dtype)])])
    box[:, 2] *= usable
    return kept, coefficients, box


def _zbuffer(view: torch.Tensor, faces: torch.Tensor, tan_half: torch.Tensor, size: int,
             cull_backfaces: bool) -> torch.Tensor:
    """Nearest (depth, face) key per pixel: ``[B * S * S]`` int64, ``_EMPTY`` for background."""
    views, pixels = view.shape[0], size * size
    zbuf = torch.full((views * pixels,), _EMPTY, dtype=torch.int64, device=view.device)
    screen, spans, in_front = _project_vertices(view, tan_half, size)
    clipped = not bool(in_front.all())
    corners = faces.T.contiguous()
    for b in range(views):
        for start in range(0, faces.shape[0], FACE_BUDGET):
            kept, coefficients, box = _setup_faces(screen[b], spans[b], in_front[b] if clipped else None,
                                                   corners[:, start:start + FACE_BUDGET], cull_backfaces)
            if kept.numel() == 0:
                continue
            counts = box[:, 2].long() * box[:, 3]
            ends = counts.cumsum(0)
            # Per kept face: cols per row, first pixel of its box, face id.
            base = b * pixels + box[:, 1] * size + box[:, 0]
            info = torch.stack([box[:, 2], base, (kept + start).int()])
            lo = 0
            while lo < len(counts):
                # Largest run of faces whose candidates fit the budget (always at least one face).
                first = ends[lo] - counts[lo]
                hi = max(int(torch.searchsorted(ends, first + CANDIDATE_BUDGET, right=True)), lo + 1)
                starts = (ends[lo:hi] - counts[lo:hi] - first).int()[None]
                _scatter_candidates(zbuf, coefficients[:, lo:hi], torch.cat([starts, info[:, lo:hi]]), counts[lo:hi],
                                    size)
                lo = hi
    return zbuf


def _scatter_candidates(zbuf, coefficients, info, counts, size) -> None:
    """Test each face's box pixels against its edges and keep the nearest hit per pixel."""
    total = int(counts.sum())
    if total == 0:
        return
    owner = torch.repeat_interleave(torch.arange(len(counts), device=zbuf.device), counts, output_size=total)
    c = coefficients.index_select(1, owner)  # [14, n]
    start, ncols, base, face = info.index_select(1, owner)  # [4, n] int32
    local = torch.arange(total, dtype=torch.int32, device=zbuf.device) - start
    row = torch.div(local, ncols, rounding_mode="floor")
    col = local - row * ncols
    centre = 0.5 - size / 2
    px = c[12] + centre + col.to(c.dtype)
    py = c[13] + centre + row.to(c.dtype)
    hit = torch.addcmul(torch.addcmul(c[6], c[0], px), c[3], py) >= 0
    hit &= torch.addcmul(torch.addcmul(c[7], c[1], px), c[4], py) >= 0
    hit &= torch.addcmul(torch.addcmul(c[8], c[2], px), c[5], py) >= 0
    inverse_depth = torch.addcmul(torch.addcmul(c[11], c[9], px), c[10], py)
    hit &= inverse_depth > 0
    key = ((1 / inverse_depth).view(torch.int32).to(torch.int64) << 32) | face.to(torch.int64)
    key = torch.where(hit, key, _EMPTY)
    zbuf.scatter_reduce_(0, (base + row * size + col).to(torch.int64), key, "amin")


def pixel_directions(pixels: torch.Tensor, size: int, tan_half: torch.Tensor, dtype) -> torch.Tensor:
    """View-space rays (z = -1) through the centres of flat pixel indices: ``[N]`` -> ``[3, N]``."""
    views = torch.div(pixels, size * size, rounding_mode="floor")
    rest = pixels - views * size * size
    row = torch.div(rest, size, rounding_mode="floor")
    col = rest - row * size
    t = tan_half.to(dtype)[views]
    x = ((col.to(dtype) + 0.5) * (2.0 / size) - 1) * t
    y = -((row.to(dtype) + 0.5) * (2.0 / size) - 1) * t
    return torch.stack([x, y, -torch.ones_like(x)])


def visible_triangles(vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras, pixels: torch.Tensor,
                      face_ids: torch.Tensor, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """View-space corners of the face seen at each foreground pixel, and each pixel's view.

    Only the ``N`` visible corners are transformed, so the autograd graph is O(pixels), not
    O(views x vertices). The corners are planar (a contiguous row per corner and coordinate):
    row-major ``[N, 3]`` columns are slow to compute with on CPU.

    Args:
        vertices: ``[V, 3]`` or ``[B, V, 3]`` world-space positions.
        pixels: ``[N]`` flat foreground pixel indices, sorted; face_ids: ``[N]`` the face seen at each.

    Returns:
        ``([3 corners, 3 coordinates, N] view-space corners in the vertices' dtype, [N] int64 view)``.
    """
    batch = torch.div(pixels, size * size, rounding_mode="floor")
    corner_ids = gather_rows(faces, face_ids)
    if vertices.dim() == 3:
        corner_ids = corner_ids + (batch * vertices.shape[1])[:, None]
    table = vertices.reshape(-1, 3)
    matrix = cameras.world_to_view.to(vertices.dtype)
    # Foreground pixels are sorted by view: one small matrix product per view and corner.
    ends = torch.searchsorted(pixels, torch.arange(1, len(matrix) + 1, device=pixels.device) * (size * size)).tolist()
    corners = []
    for ids in corner_ids.T:
        world = table.index_select(0, ids)  # [N, 3]
        parts, start = [], 0
        for b, end in enumerate(ends):
            if end > start:
                parts.append(torch.addmm(matrix[b, :3, 3:], matrix[b, :3, :3], world[start:end].T))
            start = end
        corners.append(torch.cat(parts, 1) if parts else world.T)
    return torch.stack(corners), batch


def _ray_hits(tri: torch.Tensor, direction: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Barycentrics ``[N, 3]`` and depth ``[N]`` where rays from the origin meet the planes of ``tri``.

    Moller-Trumbore on edge vectors relative to corner 0: well conditioned even for tiny faces
    (triple products of the corners themselves would cancel most digits). With ``d_z = -1`` the
    ray parameter is the view-space depth.

    Args:
        tri: ``[3, 3, N]`` planar view-space corners; direction: ``[3, N]`` planar rays.
    """
    v0, v1, v2 = tri
    e1, e2 = v1 - v0, v2 - v0
    h = cross(direction, e2)
    inverse = 1 / (e1 * h).sum(0)
    s = -v0
    q = cross(s, e1)
    u = (s * h).sum(0) * inverse
    v = (direction * q).sum(0) * inverse
    depth = (e2 * q).sum(0) * inverse
    return torch.stack([1 - u - v, u, v], 1), depth


def rasterize(vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras, image_size: int,
              cull_backfaces: bool = False) -> Fragments:
    """Rasterize a triangle mesh into ``B`` square images, one per camera.

    Args:
        vertices: ``[V, 3]`` float (shared by all views) or ``[B, V, 3]`` float (one per view),
            world space; float32 or float64 (the barycentrics follow this dtype).
        faces: ``[F, 3]`` int64 vertex indices, counter-clockwise seen from outside.
        cameras: ``B`` cameras (:func:`~text2mesh.pipeline.cameras.look_at_cameras`), on the
            vertices' device.
        image_size: side ``S`` of the square images in pixels.
        cull_backfaces: skip faces whose counter-clockwise side faces away from the camera.

    Returns:
        :class:`Fragments` with ``[B, S, S]`` layouts. Only ``bary`` / ``foreground_bary`` and
        ``depth`` carry gradients; visibility itself is discrete.

    Raises:
        MeshError: on malformed vertices or faces.
        ConfigError: on an invalid image size.
    """
    if not isinstance(cameras, Cameras):
        raise ConfigError("cameras must be a Cameras object; make one with look_at_cameras(...)")
    check_mesh(vertices, faces, len(cameras))
    _check_image_size(image_size)
    if cameras.device != vertices.device:
        raise ConfigError(f"cameras are on {cameras.device} but vertices on {vertices.device}; use cameras.to(...)")
    size, views = image_size, len(cameras)
    tan_half = torch.tan(cameras.fov.float() / 2)
    with torch.no_grad():
        view = cameras.world_to_view_points(vertices.detach().float())  # [B, V, 3]
        zbuf = _zbuffer(view, faces, tan_half, size, cull_backfaces)
        pixels = (zbuf != _EMPTY).nonzero().squeeze(1)
        visible = zbuf.index_select(0, pixels) & _ID_MASK
        face_ids = torch.full((views * size * size,), -1, dtype=torch.int64, device=vertices.device)
        face_ids[pixels] = visible
        mask = face_ids >= 0
    tri, _ = visible_triangles(vertices, faces, cameras, pixels, visible, size)
    direction = pixel_directions(pixels, size, tan_half, tri.dtype)
    bary, depth = _ray_hits(tri, direction)
    dtype, device = bary.dtype, bary.device
    full_bary = torch.zeros(views * size * size, 3, dtype=dtype, device=device).index_copy(0, pixels, bary)
    full_depth = torch.zeros(views * size * size, dtype=dtype, device=device).index_copy(0, pixels, depth)
    shape = (views, size, size)
    return Fragments(face_ids.view(shape), full_depth.view(shape), full_bary.view(*shape, 3), mask.view(shape),
                     pixels, bary, vertices, tri)


def interpolate(attributes: torch.Tensor, faces: torch.Tensor, fragments: Fragments) -> torch.Tensor:
    """Interpolate per-vertex attributes to the pixels with the fragments' barycentrics.

    Args:
        attributes: ``[V, C]`` float (shared by all views) or ``[B, V, C]`` float (per view).
        faces: ``[F, 3]`` int64, the faces the fragments were rasterized from.
        fragments: from :func:`rasterize` (``B`` views of ``S x S`` pixels).

    Returns:
        ``[B, S, S, C]`` float, zeros on background pixels; differentiable w.r.t. ``attributes``
        and, through the barycentrics, the vertex positions.

    Raises:
        MeshError: if the attributes do not fit the fragments.
    """
    views, size = fragments.face_ids.shape[0], fragments.image_size
    if not isinstance(attributes, torch.Tensor) or not attributes.is_floating_point() or attributes.dim() not in (2, 3):
        raise MeshError("attributes must be a floating-point tensor of shape [V, C] or [B, V, C]")
    if attributes.dim() == 3 and attributes.shape[0] != views:
        raise MeshError(f"attributes are batched for {attributes.shape[0]} views but the fragments have {views}")
    if not isinstance(faces, torch.Tensor) or faces.dtype != torch.int64 or faces.dim() != 2 or faces.shape[1] != 3:
        raise MeshError("faces must be an int64 torch tensor of shape [F, 3]")
    count, channels = attributes.shape[-2], attributes.shape[-1]
    pixels = fragments.foreground_pixels
    if pixels.numel() and faces.numel() and faces.max() >= count:
        raise MeshError(f"faces index vertex {int(faces.max())} but attributes have only {count} rows")
    corner_ids = gather_rows(faces, gather_rows(fragments.face_ids.reshape(-1), pixels))
    if attributes.dim() == 3:
        batch = torch.div(pixels, size * size, rounding_mode="floor")
        corner_ids = corner_ids + (batch * count)[:, None]
    values = gather_rows(attributes.reshape(-1, channels), corner_ids)  # [N, 3, C]
    bary = fragments.foreground_bary.to(values.dtype)
    mixed = torch.einsum("nk,nkc->nc", bary, values)
    out = torch.zeros(views * size * size, channels, dtype=mixed.dtype, device=mixed.device)
    return out.index_copy(0, pixels, mixed).view(views, size, size, channels)
