"""Shading of rasterized fragments: albedo times spherical-harmonic lighting of per-pixel normals.

The lighting is the reference code's: second-order spherical harmonics with coefficients
``[1, 1, 1, 1, 0, 0, 0, 0, 0]`` on view-space normals, i.e. ``0.282 + 0.489 (nx + ny + nz)``,
a light from the upper right front. Normals come from the current (displaced) vertex positions,
so displacements change the shading and receive gradients. Faces are lit on the side facing the
camera (two-sided), which keeps open and non-manifold surfaces visible from behind.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from text2mesh.errors import ConfigError, MeshError
from text2mesh.io.colors import GRAY, as_rgb
from text2mesh.pipeline.render.cameras import Cameras
from text2mesh.pipeline.render.fragments import (
    Fragments,
    PixelGeometry,
    corner_values,
    cross,
    dot,
    fragment_corner_ids,
    mix,
    pixel_bary,
    visible_triangles,
)
from text2mesh.pipeline.render.rasterizer import check_mesh, rasterize

__all__ = ["Render", "shade", "render", "light", "GRAY"]

_SH_BAND0 = 0.28209479177387814  # 1 / (2 sqrt(pi))
_SH_BAND1 = 0.4886025119029199  # sqrt(3) / (2 sqrt(pi))


@dataclass
class Render:
    """Shaded images of ``B`` views.

    Attributes:
        image: ``[B, S, S, 3]`` float in [0, 1] (background colour where ``mask`` is False).
        mask: ``[B, S, S]`` bool, True on the mesh.
        face_ids: ``[B, S, S]`` int64, visible face per pixel, -1 for background.
        depth: ``[B, S, S]`` float, view-space depth of the visible surface, 0 for background.
    """

    image: torch.Tensor
    mask: torch.Tensor
    face_ids: torch.Tensor
    depth: torch.Tensor


def _background(background, dtype, device) -> torch.Tensor:
    if isinstance(background, torch.Tensor):
        background = background.detach().cpu()
    rgb = as_rgb(background)
    if rgb is None:
        raise ConfigError(f"background must be three numbers in [0, 1], got {background!r}")
    return torch.tensor(rgb, dtype=dtype, device=device)


def _check_colors(colors, vertices: torch.Tensor, views: int) -> None:
    if not isinstance(colors, torch.Tensor) or not colors.is_floating_point():
        raise MeshError("colors must be a floating-point tensor of shape [V, 3] or [B, V, 3] with values in [0, 1]")
    count = vertices.shape[-2]
    if colors.shape not in ((count, 3), (views, count, 3)):
        raise MeshError(f"colors must have shape [{count}, 3] or [{views}, {count}, 3], got {list(colors.shape)}")


def light(normal_sum):
    """The renderer's light for a unit view-space normal turned to the camera, given ``nx + ny + nz``
    (a tensor or an array of any shape): one light from the viewer's upper right, as the renderer shades."""
    return _SH_BAND0 + _SH_BAND1 * normal_sum


def _normal_sum(geometry: PixelGeometry, vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras,
                fragments: Fragments, smooth: bool) -> torch.Tensor:
    """``nx + ny + nz`` of the unit view-space normals ``[N]`` at the foreground pixels, turned to the camera.

    That sum is all the lighting needs, so the normal itself is never assembled.
    """
    corner, (edge1, edge2) = geometry.corner, geometry.edges
    face_normal = cross(edge1, edge2)
    # The camera is the view-space origin: the face is seen from its CCW side iff v0 . n < 0.
    towards = torch.where(dot(corner, face_normal) > 0, -1.0, 1.0).to(corner[0].dtype)
    if smooth:
        # Area-weighted vertex normals of the current positions (world space), interpolated, rotated.
        corners = vertices[..., faces, :]  # [(B,) F, 3, 3]
        area_normals = torch.linalg.cross(corners[..., 1, :] - corners[..., 0, :], corners[..., 2, :] - corners[..., 0, :])
        vertex_normals = torch.zeros_like(vertices).index_add_(-2, faces.reshape(-1),
                                                               area_normals.repeat_interleave(3, -2))
        world = mix(geometry.bary, corner_values(vertex_normals, fragments, faces))
        rotation = cameras.world_to_view[:, :3, :3].to(world.dtype).index_select(0, geometry.batch)
        normal = torch.bmm(rotation, world[:, :, None]).squeeze(2).unbind(1)
    else:
        normal = face_normal
    return (normal[0] + normal[1] + normal[2]) * (towards / dot(normal, normal).sqrt().clamp(min=1e-20))


def _planar_albedo(colors: torch.Tensor, fragments: Fragments, faces: torch.Tensor,
                   geometry: PixelGeometry) -> torch.Tensor:
    """Interpolated per-vertex colours ``[3, N]`` (channel-planar: its gathers read contiguous rows)."""
    corner_ids, batch = fragment_corner_ids(fragments, faces)
    if colors.dim() == 3:
        table, offset = colors.permute(2, 0, 1).reshape(3, -1), batch * colors.shape[1]
        corner_ids = tuple(ids + offset for ids in corner_ids)
    else:
        table = colors.T.contiguous()
    b0, b1, b2 = (weight.to(colors.dtype)[None] for weight in geometry.bary)
    c0, c1, c2 = (table.index_select(1, ids) for ids in corner_ids)
    return b0 * c0 + b1 * c1 + b2 * c2


def _geometry(fragments: Fragments, vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras) -> PixelGeometry:
    """The fragments' own per-pixel geometry when shading the tensor they were rasterized from."""
    own = fragments.geometry_of(vertices)
    if own is not None:
        return own
    corner_ids, batch = fragment_corner_ids(fragments, faces)
    v0, v1, v2 = visible_triangles(vertices, faces, cameras, corner_ids, batch)
    edges = tuple(a - b for a, b in zip(v1, v0)), tuple(a - b for a, b in zip(v2, v0))
    return PixelGeometry(v0, edges, pixel_bary(fragments, v0[0].dtype), None, corner_ids, batch)


def shade(fragments: Fragments, vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras,
          colors: torch.Tensor | None = None, background=(1.0, 1.0, 1.0), *, smooth_normals: bool = False) -> Render:
    """Shade rasterized fragments: ``clamp(albedo * (0.282 + 0.489 (nx + ny + nz)), 0, 1)``.

    Args:
        fragments: from :func:`~text2mesh.pipeline.render.rasterizer.rasterize` of these vertices/faces.
        vertices: ``[V, 3]`` or ``[B, V, 3]`` float world-space positions (the displaced mesh).
        faces: ``[F, 3]`` int64.
        cameras: the ``B`` cameras the fragments were rasterized with.
        colors: ``[V, 3]`` or ``[B, V, 3]`` float per-vertex albedo in [0, 1]; None for the plain
            gray mesh (albedo :data:`GRAY`).
        background: three floats in [0, 1], the colour of pixels outside the mesh.
        smooth_normals: light with interpolated area-weighted vertex normals (of the current
            positions) instead of flat face normals.

    Returns:
        :class:`Render`; ``image`` is differentiable w.r.t. ``colors`` and ``vertices``.

    Raises:
        MeshError: on malformed vertices, faces or colours.
        ConfigError: on an invalid background colour.
    """
    check_mesh(vertices, faces, len(cameras))
    if fragments.face_ids.shape[0] != len(cameras):
        raise ConfigError(f"fragments have {fragments.face_ids.shape[0]} views but there are {len(cameras)} cameras")
    if colors is not None:
        _check_colors(colors, vertices, len(cameras))
    dtype = vertices.dtype if colors is None else torch.promote_types(vertices.dtype, colors.dtype)
    colour_bg = _background(background, dtype, vertices.device)
    views, size = fragments.face_ids.shape[0], fragments.image_size
    pixels = fragments.foreground_pixels
    geometry = _geometry(fragments, vertices, faces, cameras)
    shared = geometry is fragments.geometry_of(vertices)  # the colour and the gray shading of one render
    key = ("light", smooth_normals, dtype)
    light = fragments.shading_cache.get(key) if shared else None
    if light is None:
        normal_sum = _normal_sum(geometry, vertices, faces, cameras, fragments, smooth_normals)
        light = (_SH_BAND0 + _SH_BAND1 * normal_sum).to(dtype)[:, None]
        if shared:
            fragments.shading_cache[key] = light
    light = light.view(-1)
    if colors is None:
        rgb = (GRAY * light).clamp(0, 1).expand(3, -1)
    else:
        rgb = (_planar_albedo(colors.to(dtype), fragments, faces, geometry) * light).clamp(0, 1)
    # One flat scatter of the pixels' channels ([3, N] planar): much faster than copying [N, 3] rows.
    channels = fragments.shading_cache.get("channels")
    if channels is None:
        channels = (pixels[None] * 3 + torch.arange(3, device=pixels.device)[:, None]).view(-1)
        fragments.shading_cache["channels"] = channels
    image = colour_bg.repeat(views * size * size).scatter(0, channels, rgb.reshape(-1))
    return Render(image.view(views, size, size, 3), fragments.mask, fragments.face_ids, fragments.depth)


def render(vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras, image_size: int,
           colors: torch.Tensor | None = None, background=(1.0, 1.0, 1.0), *, smooth_normals: bool = False,
           cull_backfaces: bool = False) -> Render:
    """Rasterize and shade a mesh from ``B`` cameras (see :func:`rasterize` and :func:`shade`).

    Args:
        vertices: ``[V, 3]`` or ``[B, V, 3]`` float world-space positions.
        faces: ``[F, 3]`` int64, counter-clockwise seen from outside.
        cameras: ``B`` cameras on the vertices' device.
        image_size: side ``S`` of the square images in pixels.
        colors: ``[V, 3]`` or ``[B, V, 3]`` float albedo in [0, 1], or None for plain gray.
        background: three floats in [0, 1].
        smooth_normals: interpolated vertex normals instead of flat face normals.
        cull_backfaces: skip faces wound clockwise towards the camera (only for closed meshes wound
            outwards, see :func:`text2mesh.io.statistics.outward_closed`, where it changes nothing).

    Returns:
        :class:`Render` with ``[B, S, S, ...]`` tensors, differentiable w.r.t. colours and vertices.
    """
    fragments = rasterize(vertices, faces, cameras, image_size, cull_backfaces)
    return shade(fragments, vertices, faces, cameras, colors, background, smooth_normals=smooth_normals)
