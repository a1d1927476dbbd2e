"""Shading of rasterized fragments: albedo times spherical-harmonic lighting of per-pixel normals.

The lighting is the reference code's: second-order spherical harmonics with coefficients
``[1, 1, 1, 1, 0, 0, 0, 0, 0]`` on view-space normals, i.e. ``0.282 + 0.489 (nx + ny + nz)``,
a light from the upper right front. Normals come from the current (displaced) vertex positions,
so displacements change the shading and receive gradients. Faces are lit on the side facing the
camera (two-sided), which keeps open and non-manifold surfaces visible from behind.

With a :class:`Material` (per-vertex roughness and metallic) the colours are an sRGB base colour
and each pixel is shaded physically instead: the glTF metallic-roughness BRDF of
:mod:`~text2mesh.pipeline.render.pbr` under a :class:`~text2mesh.pipeline.render.lights.LightRig`
(the studio rig unless told), in linear light, clamped to [0, 1] and encoded as sRGB. Without one
the shading is the reference recipe above, unchanged to the bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from text2mesh.errors import ConfigError, MeshError
from text2mesh.io.colors import GRAY, as_rgb
from text2mesh.pipeline.render.cameras import Cameras
from text2mesh.pipeline.render.fragments import (
    Vector,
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
from text2mesh.pipeline.render.lights import LightRig, check_rig, studio_rig
from text2mesh.pipeline.render.pbr import linear_to_srgb, planar_radiance, srgb_to_linear
from text2mesh.pipeline.render.rasterizer import check_mesh, rasterize

__all__ = ["Render", "Material", "shade", "render", "light", "GRAY"]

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


@dataclass
class Material:
    """Per-vertex physically based material parameters (the colours passed beside it are the base colour).

    Attributes:
        roughness: ``[V]`` or ``[B, V]`` float in [0, 1] (perceptual roughness; alpha = roughness^2,
            and below 0.04 it shades as 0.04, see :data:`~text2mesh.pipeline.render.pbr.MIN_ROUGHNESS`).
        metallic: ``[V]`` or ``[B, V]`` float in [0, 1].

    Both are interpolated per pixel like the colours.
    """

    roughness: torch.Tensor
    metallic: torch.Tensor


def _check_material(material, vertices: torch.Tensor, views: int) -> None:
    if not isinstance(material, Material):
        raise ConfigError(f"material must be a render.shading.Material or None, got {type(material).__name__}")
    count = vertices.shape[-2]
    for name in ("roughness", "metallic"):
        value = getattr(material, name)
        if not isinstance(value, torch.Tensor) or not value.is_floating_point():
            raise MeshError(f"material {name} must be a floating-point tensor of shape [V] or [B, V]")
        if value.shape not in ((count,), (views, count)):
            raise MeshError(f"material {name} must have shape [{count}] or [{views}, {count}], got {list(value.shape)}")
        if value.device != vertices.device:
            raise MeshError(f"material {name} is on {value.device} but vertices on {vertices.device}; move both")
        if not ((value >= 0) & (value <= 1)).all():  # NaN fails both comparisons
            raise MeshError(f"material {name} must be finite and in [0, 1]; clamp or squash it first")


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


def _view_normals(geometry: PixelGeometry, vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras,
                  fragments: Fragments, smooth: bool):
    """``(normal, towards)``: un-normalized planar view-space normals at the foreground pixels, and the
    sign ``[N]`` (+1 or -1) that turns each to the camera."""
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
    return normal, towards


def _normal_sum(geometry: PixelGeometry, vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras,
                fragments: Fragments, smooth: bool) -> torch.Tensor:
    """``nx + ny + nz`` of the unit view-space normals ``[N]`` at the foreground pixels, turned to the camera.

    That sum is all the lighting needs, so the normal itself is never assembled.
    """
    normal, towards = _view_normals(geometry, vertices, faces, cameras, fragments, smooth)
    return (normal[0] + normal[1] + normal[2]) * (towards / dot(normal, normal).sqrt().clamp(min=1e-20))


def _planar_albedo(colors: torch.Tensor, fragments: Fragments, faces: torch.Tensor,
                   geometry: PixelGeometry) -> torch.Tensor:
    """Interpolated per-vertex colours ``[3, N]`` (channel-planar: its gathers read contiguous rows)."""
    corner_ids, batch = fragment_corner_ids(fragments, faces)
    if colors.dim() == 3:
        table, offset = colors.permute(2, 0, 1).reshape(3, -1), batch * colors.shape[1]
        corner_ids = tuple(ids + offset for ids in corner_ids)
    else:
        table = torch.stack(colors.unbind(1))  # colors.T.contiguous(), ~5 times faster on CPU
    b0, b1, b2 = (weight.to(colors.dtype)[None] for weight in geometry.bary)
    c0, c1, c2 = (table.index_select(1, ids) for ids in corner_ids)
    return b0 * c0 + b1 * c1 + b2 * c2


def _planar_values(tables: list[torch.Tensor], fragments: Fragments, faces: torch.Tensor,
                   geometry: PixelGeometry) -> torch.Tensor:
    """Per-vertex channels interpolated at the pixels: ``[C, N]`` from tables ``[V, c]``/``[B, V, c]`` (C = sum c).

    The tables are joined into one (batched where any is), so one gather per corner serves all channels.
    """
    corner_ids, batch = fragment_corner_ids(fragments, faces)
    if any(table.dim() == 3 for table in tables):
        views = max(table.shape[0] if table.dim() == 3 else 1 for table in tables)
        joined = torch.cat([table.expand(views, *table.shape[-2:]) for table in tables], -1)
        table, offset = joined.permute(2, 0, 1).reshape(joined.shape[-1], -1), batch * joined.shape[1]
        corner_ids = tuple(ids + offset for ids in corner_ids)
    else:
        table = torch.cat(tables, -1).T.contiguous()
    b0, b1, b2 = (weight.to(table.dtype)[None] for weight in geometry.bary)
    c0, c1, c2 = (table.index_select(1, ids) for ids in corner_ids)
    return b0 * c0 + b1 * c1 + b2 * c2


def _pbr_rgb(geometry: PixelGeometry, vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras,
             fragments: Fragments, colors: torch.Tensor | None, *, material: Material, lights: LightRig,
             smooth: bool, dtype, shared: bool) -> torch.Tensor:
    """The physically shaded sRGB values ``[3, N]`` of the foreground pixels."""
    key = ("pbr-geometry", smooth, dtype)
    directions = fragments.shading_cache.get(key) if shared else None
    if directions is None:
        normal, towards = _view_normals(geometry, vertices, faces, cameras, fragments, smooth)
        corner, (edge1, edge2), (_, b1, b2) = geometry.corner, geometry.edges, geometry.bary
        # The pixel's view-space point; the camera sits at the origin, so the viewer is at -point.
        viewer: Vector = tuple((-(c + b1 * e1 + b2 * e2)).to(dtype) for c, e1, e2 in zip(corner, edge1, edge2))
        directions = tuple((n * towards).to(dtype) for n in normal), viewer
        if shared:  # the colour and the gray shading of one render share them
            fragments.shading_cache[key] = directions
    normal, view_dir = directions
    tables = [material.roughness.to(dtype)[..., None], material.metallic.to(dtype)[..., None]]
    if colors is not None:
        tables.append(colors.to(dtype))
    values = _planar_values(tables, fragments, faces, geometry)  # [2 or 5, N], rows contiguous
    if colors is None:
        base = (torch.full_like(values[0], srgb_to_linear(torch.tensor(GRAY, dtype=torch.float64)).item()),) * 3
    else:
        # Interpolation keeps convex combinations in [0, 1] only up to rounding: clamp before the power curve.
        base = tuple(srgb_to_linear(values[2:].clamp(0, 1)).unbind(0))
    shaded = planar_radiance(base, values[0], values[1], normal, view_dir, lights)
    return linear_to_srgb(torch.stack(shaded, 0).clamp(0, 1))


class _Paint(torch.autograd.Function):
    """``canvas.scatter_(0, index, values)`` for a canvas that takes no gradient, distinct ``index``.

    Autograd's scatter sends the gradient back through ``gather``, which on CPU is about three
    times slower than ``index_select`` of the same elements (3.2 against 0.9 ms for a 224 px render
    of 5 views); with distinct indices the two are the same copy.
    """

    @staticmethod
    def forward(ctx, canvas: torch.Tensor, index: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(index)
        ctx.mark_dirty(canvas)
        return canvas.scatter_(0, index, values)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        (index,) = ctx.saved_tensors
        return None, None, grad.index_select(0, index)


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
          colors: torch.Tensor | None = None, background=(1.0, 1.0, 1.0), *, smooth_normals: bool = False,
          material: Material | None = None, lights: LightRig | None = None) -> Render:
    """Shade rasterized fragments: ``clamp(albedo * (0.282 + 0.489 (nx + ny + nz)), 0, 1)``, or physically.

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
        material: per-vertex roughness and metallic: shade with the glTF metallic-roughness BRDF,
            ``colors`` (or :data:`GRAY`) being the sRGB base colour; per pixel the base is decoded
            to linear, lit by ``lights`` with the unit normal turned to the camera and the view
            direction ``normalize(-point)``, clamped to [0, 1] and encoded as sRGB. None: the
            reference diffuse shading, bit for bit as before materials existed.
        lights: the view-space :class:`LightRig` of a material's shading (on the vertices' device);
            None means :func:`~text2mesh.pipeline.render.lights.studio_rig`. Checked, but unused
            without a material.

    Returns:
        :class:`Render`; ``image`` is differentiable w.r.t. ``colors``, ``vertices``, the material
        and the lights' tensors.

    Raises:
        MeshError: on malformed vertices, faces, colours or material values.
        ConfigError: on an invalid background colour, material object or light rig.
    """
    if not fragments.checked(vertices, faces):
        check_mesh(vertices, faces, len(cameras))
    if fragments.face_ids.shape[0] != len(cameras):
        raise ConfigError(f"fragments have {fragments.face_ids.shape[0]} views but there are {len(cameras)} cameras")
    if colors is not None:
        _check_colors(colors, vertices, len(cameras))
    if lights is not None:
        check_rig(lights, vertices.device)
    if material is not None:
        _check_material(material, vertices, len(cameras))
        return _shade_material(fragments, vertices, faces, cameras, colors, background, smooth=smooth_normals,
                               material=material, lights=studio_rig().to(vertices.device) if lights is None else lights)
    dtype = vertices.dtype if colors is None else torch.promote_types(vertices.dtype, colors.dtype)
    colour_bg = _background(background, dtype, vertices.device)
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
    return _composite(fragments, rgb, colour_bg)


def _composite(fragments: Fragments, rgb: torch.Tensor, colour_bg: torch.Tensor) -> Render:
    """The :class:`Render` of foreground values ``rgb`` ``[3, N]`` over the background colour ``[3]``."""
    views, size, pixels = fragments.face_ids.shape[0], fragments.image_size, fragments.foreground_pixels
    # One flat scatter of the pixels' channels ([3, N] planar): much faster than copying [N, 3] rows.
    channels = fragments.shading_cache.get("channels")
    if channels is None:
        channels = (pixels[None] * 3 + torch.arange(3, device=pixels.device)[:, None]).view(-1)
        fragments.shading_cache["channels"] = channels
    # The background a row at a time, then the rows: repeating a 3-vector B * S * S times in one
    # go is a strided copy about 15 times slower on CPU (1.6 ms a 224 px render of 5 views).
    canvas = colour_bg.repeat(size).repeat(views * size)
    image = _Paint.apply(canvas, channels, rgb.reshape(-1))
    return Render(image.view(views, size, size, 3), fragments.mask, fragments.face_ids, fragments.depth)


def _shade_material(fragments: Fragments, vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras,
                    colors: torch.Tensor | None, background, *, smooth: bool, material: Material,
                    lights: LightRig) -> Render:
    """:func:`shade` with a material (inputs already checked)."""
    dtype = vertices.dtype
    for value in (colors, material.roughness, material.metallic):
        if value is not None:
            dtype = torch.promote_types(dtype, value.dtype)
    geometry = _geometry(fragments, vertices, faces, cameras)
    shared = geometry is fragments.geometry_of(vertices)
    rgb = _pbr_rgb(geometry, vertices, faces, cameras, fragments, colors, material=material, lights=lights,
                   smooth=smooth, dtype=dtype, shared=shared)
    return _composite(fragments, rgb, _background(background, dtype, vertices.device))


def render(vertices: torch.Tensor, faces: torch.Tensor, cameras: Cameras, image_size: int,
           colors: torch.Tensor | None = None, background=(1.0, 1.0, 1.0), *, smooth_normals: bool = False,
           cull_backfaces: bool = False, material: Material | None = None, lights: LightRig | None = None) -> Render:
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
        material: per-vertex roughness and metallic for physically based shading (see :func:`shade`).
        lights: the light rig of a material's shading; None for the studio rig.

    Returns:
        :class:`Render` with ``[B, S, S, ...]`` tensors, differentiable w.r.t. colours and vertices.
    """
    fragments = rasterize(vertices, faces, cameras, image_size, cull_backfaces)
    return shade(fragments, vertices, faces, cameras, colors, background, smooth_normals=smooth_normals,
                 material=material, lights=lights)
