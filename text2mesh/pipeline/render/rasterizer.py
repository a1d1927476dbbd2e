"""A differentiable triangle rasterizer in plain torch (CPU and CUDA, same code).

Rasterize-then-interpolate: visibility is decided discretely (a z-buffer over pixel centres, no
autograd), then the barycentric coordinates of the visible face at every foreground pixel are
recomputed differentiably from the vertex positions, so gradients reach vertex positions and any
per-vertex attribute interpolated with them.

The cost follows the pixels the faces cover, not faces x pixels nor their bounding boxes: each
face's box is cut into rows, narrow rows test their few pixel centres against the face's edge
functions and wide rows find the two ends of their covered run (:func:`_row_spans`), so only
covered pixels are visited. The nearest face per pixel wins through a ``scatter_reduce`` minimum
over an int64 key ``(float32 depth bits << 32) | face id`` (positive float32 values order like
their bit patterns). Faces whose box holds no pixel centre, or that face away when the caller
culls back faces (closed meshes wound outwards), are dropped before any of that. Edge functions
live in screen space; a shared edge gives opposite values in its two faces, so a closed mesh
leaves no cracks.

The differentiable part works per foreground pixel on planar tensors (one ``[N]`` tensor per
coordinate): the barycentrics are those of the point where the view-space ray through the pixel
centre meets the plane of the visible face (perspective-correct by construction).
"""

from __future__ import annotations

import torch

from text2mesh.errors import ConfigError, MeshError
from text2mesh.pipeline.render._chunks import candidate_chunks
from text2mesh.pipeline.render.cameras import Cameras
from text2mesh.pipeline.render.fragments import (
    Fragments,
    PixelGeometry,
    corner_values,
    mix,
    pixel_bary,
    pixel_corner_ids,
    pixel_directions,
    pixel_views,
    planar_faces,
    ray_hits,
    visible_triangles,
)

__all__ = ["Fragments", "rasterize", "interpolate"]


# Faces with a vertex closer to the camera plane than this (view-space depth) are not drawn.
NEAR_PLANE = 1e-3
# Upper bound on (face, pixel) candidates tested at once; bounds memory for big triangles (the
# chunking of render/_chunks.py, which the UV rasterizer shares).
CANDIDATE_BUDGET = 1 << 22
# Upper bound on faces set up at once (per view); bounds memory for big meshes.
FACE_BUDGET = 1 << 20
# Whole views of a small mesh are set up together, up to this many (view, face) pairs at once: a
# pass costs ~300 small operations whatever its size, most of the z-buffer's time at 1k faces
# when each view had its own. Bigger meshes keep a pass per view (cache-sized tables, no
# offset vertex indices).
VIEW_GROUP_BUDGET = 1 << 17
# Rows of a face's box up to this many pixels wide are tested pixel by pixel; wider ones have
# the ends of their covered run searched for.
NARROW_ROW = 4
_EMPTY = torch.iinfo(torch.int64).max
_ID_MASK = 0xFFFFFFFF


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


def _project_vertices(view: torch.Tensor, tan_half: torch.Tensor, size: int):
    """Per-vertex screen data for the z-buffer.

    Screen coordinates are in pixels with the origin at the image centre, x right and y down,
    so pixel ``(row, col)`` has its centre at ``(col + 0.5 - S / 2, row + 0.5 - S / 2)``.

    Returns:
        ``screen [3, B, V]`` float32 (rows x, y, inverse depth), ``spans [B, V, 4]`` int16 (first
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
    return torch.stack([x, y, inverse]), spans, in_front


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
    if cull_backfaces:  # drop the faces seen from behind before any more work on them
        front = (area < 0).nonzero().squeeze(1)
        kept, box, area, c0, c1, c2, x0, y0, inverse0, x1, y1, inverse1, x2, y2, inverse2 = (
            t.index_select(0, front) for t in (kept, box, area, c0, c1, c2, x0, y0, inverse0, x1, y1, inverse1,
                                               x2, y2, inverse2))
    usable = area != 0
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
             cull_backfaces: bool, corners: torch.Tensor | None = None) -> torch.Tensor:
    """Nearest (depth, face) key per pixel: ``[B * S * S]`` int64, ``_EMPTY`` for background.

    ``corners``: :func:`planar_faces` of ``faces`` where the caller has it already.
    """
    views, count, pixels = view.shape[0], view.shape[1], size * size
    zbuf = torch.full((views * pixels,), _EMPTY, dtype=torch.int64, device=view.device)
    screen, spans, in_front = _project_vertices(view, tan_half, size)
    clipped = not bool(in_front.all())
    corners = planar_faces(faces) if corners is None else corners
    faces_count = faces.shape[0]
    group = max(1, min(views, min(VIEW_GROUP_BUDGET, FACE_BUDGET) // max(1, faces_count)))
    ends = torch.arange(1, group + 1, device=view.device) * faces_count  # one past each view's pairs
    for b in range(0, views, group):
        together = min(group, views - b)
        # The group's views side by side: vertex v of view b + j is row j * V + v of its tables,
        # and pair j * F + f is face f seen from that view (views alone take the faces as they are).
        tables = (screen[:, b:b + together].reshape(3, -1), spans[b:b + together].reshape(-1, 4),
                  in_front[b:b + together].reshape(-1) if clipped else None)
        if together == 1:
            passes = [(start, corners[:, start:start + FACE_BUDGET]) for start in range(0, faces_count, FACE_BUDGET)]
        else:
            shift = torch.arange(together, device=view.device)[:, None] * count
            passes = [(0, (corners[:, None, :] + shift).view(3, -1))]
        for start, pairs in passes:
            kept, coefficients, box = _setup_faces(*tables, pairs, cull_backfaces)
            if kept.numel() == 0:
                continue
            if together == 1:
                face_id, offset = kept + start, b * pixels
            else:  # the view of each (sorted) pair by search, not integer division (slow on CPU)
                seen_from = torch.searchsorted(ends[:together], kept, right=True)
                face_id, offset = kept - seen_from * faces_count, (seen_from + b) * pixels
            _scatter_spans(zbuf, coefficients, box, size, face_id, offset)
    return zbuf


def _scatter_spans(zbuf, coefficients, box, size: int, face_id, offset) -> None:
    """Scatter the covered pixels of a pass's faces into ``zbuf``.

    ``face_id`` ``[K]``: each kept face's id; ``offset``: the index in ``zbuf`` of its view's first
    pixel, ``[K]`` or one int for a pass of a single view.
    """
    face, row, first, counts = _row_spans(coefficients, box, size)
    # Per (face, row) span: its first pixel, the inverse depth at column 0 of the row and its
    # slope along the row, the face id.
    centre = 0.5 - size / 2
    depth_row = torch.addcmul(coefficients[11].index_select(0, face), coefficients[10].index_select(0, face),
                              row.to(coefficients.dtype) + centre)
    slope = coefficients[9].index_select(0, face)
    depth_row = torch.addcmul(depth_row, slope, first + centre)
    base = (row * size).long() + first.long()
    base = base + (offset.index_select(0, face) if isinstance(offset, torch.Tensor) else offset)
    ids = face_id.index_select(0, face)
    for owner, local in candidate_chunks(counts, CANDIDATE_BUDGET):  # a budget of pixels at a time
        _scatter_pixels(zbuf, owner, local, base, depth_row, slope, ids)


def _row_spans(coefficients: torch.Tensor, box: torch.Tensor, size: int):
    """The exact run of pixel centres each face covers in each row of its box.

    A face covers the pixel centres where its three edge functions ``(C + B p_y) + A p_x`` are
    >= 0. Evaluated in float32 in that order (every face alike, so a shared edge still leaves no
    crack), each is monotone in the column along a row, since rounding is monotone; so each edge
    admits a half-line of columns; its end is estimated
    from where the edge crosses the row and confirmed by the exact test on both sides (a
    bisection over the row where that fails), and the covered run is the intersection of the
    three. Only covered pixels are then visited, instead of every pixel of the box.

    Returns:
        ``(face [P] int64 indices into the kept faces, row [P], first column [P], count [P])``,
        one entry per (face, row) with at least one covered pixel centre.
    """
    device, dtype = box.device, coefficients.dtype
    nrows = torch.where(box[:, 2] > 0, box[:, 3], 0)
    total = int(nrows.sum())
    face = torch.repeat_interleave(torch.arange(len(box), device=device), nrows, output_size=total)
    starts = (nrows.cumsum(0) - nrows).index_select(0, face)
    row = box[:, 1].index_select(0, face) + (torch.arange(total, device=device) - starts).int()
    # Columns travel as floats (exact: they are small integers) to test them without conversions.
    centre = 0.5 - size / 2
    col0 = coefficients[12].index_select(0, face)
    col1 = col0 + (box[:, 2].index_select(0, face) - 1).to(dtype)
    slope = coefficients[0:3].index_select(1, face)  # [3 edges, P]
    along = torch.addcmul(coefficients[6:9].index_select(1, face), coefficients[3:6].index_select(1, face),
                          row.to(dtype) + centre)
    width = box[:, 2].index_select(0, face)
    narrow = width <= NARROW_ROW
    # Narrow rows (most rows of small faces): test each pixel centre; wide rows: search the ends.
    pairs = narrow.nonzero().squeeze(1)
    widths = width.index_select(0, pairs)
    count = int(widths.sum())
    owner = torch.repeat_interleave(pairs, widths, output_size=count)
    column = col0.index_select(0, owner) + (torch.arange(count, device=device) - (widths.cumsum(0) - widths)
                                            .repeat_interleave(widths, output_size=count)).to(dtype)
    covered = torch.ones(count, dtype=torch.bool, device=device)
    for edge in range(3):
        covered &= torch.addcmul(along[edge].index_select(0, owner), slope[edge].index_select(0, owner),
                                 column + centre) >= 0
    # (index_select after nonzero: boolean-mask indexing is several times slower on CPU)
    hits = covered.nonzero().squeeze(1)
    owner, column = owner.index_select(0, hits), column.index_select(0, hits)
    wide = (~narrow).nonzero().squeeze(1)
    first, counts = _search_spans(slope.index_select(1, wide), along.index_select(1, wide), col0.index_select(0, wide),
                                  col1.index_select(0, wide), centre, int(box[:, 2].max()).bit_length() + 1)
    spans = (counts > 0).nonzero().squeeze(1)
    pair = torch.cat([owner, wide.index_select(0, spans)])
    return (face.index_select(0, pair), row.index_select(0, pair), torch.cat([column, first.index_select(0, spans)]),
            torch.cat([torch.ones_like(owner), counts.index_select(0, spans)]))


def _search_spans(slope, along, col0, col1, centre: float, steps: int):
    """First covered column and number of covered columns ``[P]`` of rows given by their edges ``[3, P]``."""
    rising = slope >= 0  # the covered side of the edge is towards larger columns (or the whole row)
    low, high = col0.expand(3, -1), (col1 + 1).expand(3, -1)

    def flips(column):
        """Whether the edge test at ``column`` differs from the row's start (covered if rising)."""
        return (torch.addcmul(along, slope, column + centre) >= 0) == rising

    # The column where the test flips, from the edge's crossing of the row; its rounding is
    # only trusted after checking the exact test on both sides of a one-column margin.
    crossing = (along / slope).neg_().sub_(centre)
    estimate = torch.where(rising, crossing.ceil(), crossing.floor_().add_(1))
    estimate = torch.where(slope == 0, torch.where(along >= 0, low, high), estimate.nan_to_num_(0.0))
    lo, hi = torch.maximum(estimate - 1, low), torch.minimum(estimate + 1, high)
    good = ((lo == low) | ~flips(lo - 1)) & ((hi == high) | flips(hi))
    lo, hi = torch.where(good, lo, low), torch.where(good, hi, high)
    _bisect(lo, hi, flips, 2)
    unsure = (lo < hi).view(-1).nonzero().squeeze(1)
    if unsure.numel():  # the margin missed (nearly horizontal edges): bisect those over the whole row
        part = tuple(t.reshape(-1).index_select(0, unsure) for t in (lo, hi, along, slope, rising))

        def flips_part(column):
            return (torch.addcmul(part[2], part[3], column + centre) >= 0) == part[4]

        _bisect(part[0], part[1], flips_part, steps)
        lo.view(-1).index_copy_(0, unsure, part[0])
    first = torch.where(rising, lo, col0).unbind()
    last = torch.where(rising, col1, lo - 1).unbind()
    # Elementwise rather than a reduction over the first dimension, which is slow on CPU.
    first = torch.maximum(torch.maximum(first[0], first[1]), first[2])
    last = torch.minimum(torch.minimum(last[0], last[1]), last[2])
    return first, (last - first + 1).clamp_(min=0).long()


def _bisect(lo: torch.Tensor, hi: torch.Tensor, flips, steps: int) -> None:
    """Narrow brackets ``lo <= first flip <= hi`` in place to ``lo == hi`` (``flips`` monotone)."""
    for _ in range(steps):
        mid = (lo + hi).mul_(0.5).floor_()
        flipped = flips(mid) & (lo < hi)
        hi.copy_(torch.where(flipped, mid, hi))
        lo.copy_(torch.where(flipped | (lo >= hi), lo, mid + 1))


def _scatter_pixels(zbuf, owner, local, base, depth_start, slope, face) -> None:
    """Keep the nearest face at each given pixel of the spans (spans are exact coverage).

    Args:
        owner, local: ``[M]`` int64, each pixel's span and its column offset in the span
            (:func:`candidate_chunks`).
        base, depth_start, slope, face: ``[P]`` per span: its first pixel's index in ``zbuf``, the
            inverse depth there and its step along the row, the face id.
    """
    inverse_depth = torch.addcmul(depth_start.index_select(0, owner), slope.index_select(0, owner),
                                  local.to(slope.dtype))
    key = ((1 / inverse_depth).view(torch.int32).to(torch.int64) << 32) | face.index_select(0, owner)
    key = torch.where(inverse_depth > 0, key, _EMPTY)
    zbuf.scatter_reduce_(0, base.index_select(0, owner) + local, key, "amin")


def rasterize(vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras, image_size: int,
              cull_backfaces: bool = False) -> Fragments:
    """Rasterize a triangle mesh into ``B`` square images, one per camera.

    Args:
        vertices: ``[V, 3]`` float (shared by all views) or ``[B, V, 3]`` float (one per view),
            world space; float32 or float64 (the barycentrics follow this dtype).
        faces: ``[F, 3]`` int64 vertex indices, counter-clockwise seen from outside.
        cameras: ``B`` cameras (:func:`~text2mesh.pipeline.render.cameras.look_at_cameras`), on the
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
        planar = planar_faces(faces)  # for the z-buffer and the visible faces' corners alike
        zbuf = _zbuffer(view, faces, tan_half, size, cull_backfaces, planar)
        pixels = (zbuf != _EMPTY).nonzero().squeeze(1)
        visible = zbuf.index_select(0, pixels) & _ID_MASK
        # scatter_ rather than an indexed assignment (index_put_): the same copy, several times faster on CPU.
        face_ids = torch.full((views * size * size,), -1, dtype=torch.int64, device=vertices.device)
        face_ids.scatter_(0, pixels, visible)
        mask = face_ids >= 0
        batch = pixel_views(pixels, size, views)
        corner_ids = pixel_corner_ids(faces, visible, planar)
    corners = visible_triangles(vertices, faces, cameras, corner_ids, batch)
    direction = pixel_directions(pixels, batch, size, tan_half, vertices.dtype)
    corner, edge1, edge2, bary, depth = ray_hits(corners, direction)
    shape = (views, size, size)
    geometry = PixelGeometry(corner, (edge1, edge2), bary, depth, corner_ids, batch)
    return Fragments(face_ids.view(shape), mask.view(shape), pixels, geometry=geometry, source=vertices,
                     source_faces=faces)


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
    bary = pixel_bary(fragments, attributes.dtype)
    mixed = mix(bary, corner_values(attributes, fragments, faces))
    out = torch.zeros(views * size * size, channels, dtype=mixed.dtype, device=mixed.device)
    return out.index_copy(0, pixels, mixed).view(views, size, size, channels)
