"""Bake a style into texture maps: base colour, displacement and a tangent-space normal map (and,
for a ``--material pbr`` style, roughness and metallic maps).

Every texel inside a chart of a :class:`~text2mesh.io.uv.UVLayout` is a point on the undisplaced
surface (found by rasterizing the layout's triangles in UV space,
:func:`~text2mesh.pipeline.render.uv_rasterizer.uv_rasterize`). Its colour, material and displacement are
either interpolated from the vertices' (``interpolate``: exactly what training rendered) or the
style field's at that point (``field``: a smooth extension between the vertices the field was
trained at). The normal map holds the displaced surface's normal in the undisplaced surface's
tangent frame, from the surface gradient of the displacement (bump mapping): flat ``(0, 0, 1)``
where nothing moves. Each chart is then dilated a few texels beyond its border, so that
mipmapping and bilinear filtering do not pull in the empty gutter.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import torch

from text2mesh.io.uv import DEFAULT_PADDING, UVLayout
from text2mesh.pipeline.field.displacement import normal_component
from text2mesh.pipeline.progress import progress_bar
from text2mesh.pipeline.render.uv_rasterizer import uv_rasterize
from text2mesh.pipeline.settings.stylize import check_texture_size

__all__ = ["TextureBake", "bake_maps"]

_FIELD_CHUNK = 1 << 15  # texels per field evaluation (its activations and their gradients)


@dataclass
class TextureBake:
    """Texture maps of a mesh and the textured copy's per-vertex frame.

    Attributes:
        layout: the UV layout the maps belong to.
        color: ``[S, S, 3]`` float32 base colour in [0, 1] (row 0 is ``v = 0``, the top).
        displacement: ``[S, S]`` float32 displacement along the normal, in the stylize frame's units.
        normal: ``[S, S, 3]`` float32 unit tangent-space normals (x along the tangent, y along the
            bitangent, z along the surface normal).
        coverage: ``[S, S]`` bool, texels whose centre lies in a chart (the rest are dilation or empty).
        normals: ``[V', 3]`` float32 unit normals of the textured copy's vertices.
        tangents: ``[V', 4]`` float32 unit tangents and handedness ``w`` (glTF ``TANGENT``): the
            bitangent is ``w * cross(normal, tangent)``.
        mode: the bake mode.
        seconds: wall time per stage (rasterize, evaluate, dilate).
        roughness, metallic: ``[S, S]`` float32 in [0, 1], baked and dilated as the colour is
            (texels no chart reaches: roughness 1, metallic 0, the diffuse copy's matte
            material); None for a style without a material.
    """

    layout: UVLayout
    color: np.ndarray
    displacement: np.ndarray
    normal: np.ndarray
    coverage: np.ndarray
    normals: np.ndarray
    tangents: np.ndarray
    mode: str
    seconds: dict = field(default_factory=dict)
    roughness: np.ndarray | None = None
    metallic: np.ndarray | None = None

    @property
    def has_material(self) -> bool:
        return self.roughness is not None


def _tangent_frames(positions: np.ndarray, normals: np.ndarray, layout: UVLayout) -> np.ndarray:
    """Per textured vertex ``[V', 4]``: the direction of increasing ``u`` on the surface, and ``w``."""
    p = positions[layout.vertex_map].astype(np.float64)
    n = normals[layout.vertex_map].astype(np.float64)
    uv, faces = layout.uvs.astype(np.float64), layout.faces
    e1, e2 = p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]]
    d1, d2 = uv[faces[:, 1]] - uv[faces[:, 0]], uv[faces[:, 2]] - uv[faces[:, 0]]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    det = np.where(np.abs(det) < 1e-20, 1e-20, det)
    tangent = (e1 * d2[:, 1:] - e2 * d1[:, 1:]) / det[:, None]
    bitangent = (e2 * d1[:, :1] - e1 * d2[:, :1]) / det[:, None]
    t_sum, b_sum = np.zeros_like(p), np.zeros_like(p)
    for k in range(3):
        np.add.at(t_sum, faces[:, k], tangent)
        np.add.at(b_sum, faces[:, k], bitangent)
    t_sum -= n * (t_sum * n).sum(1, keepdims=True)
    length = np.linalg.norm(t_sum, axis=1, keepdims=True)
    # Degenerate UVs: any direction in the tangent plane.
    fallback = np.cross(n, np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    t_sum = np.where(length > 1e-12, t_sum / np.maximum(length, 1e-12), fallback)
    t_sum /= np.linalg.norm(t_sum, axis=1, keepdims=True)
    handedness = np.where((np.cross(n, t_sum) * b_sum).sum(1) < 0, -1.0, 1.0)
    return np.concatenate([t_sum, handedness[:, None]], 1).astype(np.float32)


def _dilate(values: torch.Tensor, valid: torch.Tensor, texels: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Grow every chart ``texels`` texels into the empty ones, each copying a neighbour already filled.

    The growth runs on texel indices (one channel), and all channels are gathered once at the end.

    Args:
        values: ``[C, S, S]`` float32; valid: ``[S, S]`` bool.

    Returns:
        ``(values [C, S, S], reached [S, S] bool)``.
    """
    rows, cols = valid.shape
    source = torch.where(valid, torch.arange(rows * cols).view(rows, cols), -1)
    for _ in range(texels):
        padded = torch.nn.functional.pad(source, (1, 1, 1, 1), value=-1)
        grown = source.clone()
        for dr, dc in ((0, 1), (1, 0), (1, 2), (2, 1), (0, 0), (0, 2), (2, 0), (2, 2)):  # edges, then corners
            neighbour = padded[dr:dr + rows, dc:dc + cols]
            grown = torch.where((grown < 0) & (neighbour >= 0), neighbour, grown)
        source = grown
    reached = source >= 0
    flat = values.reshape(values.shape[0], -1)
    return flat.index_select(1, source.clamp(min=0).view(-1)).view_as(values), reached


def bake_maps(positions: np.ndarray, normals: np.ndarray, faces: np.ndarray, layout: UVLayout, *, size: int,
              colors: np.ndarray, displacement: np.ndarray,
              field_style: Callable[[torch.Tensor], tuple[torch.Tensor, ...]] | None = None,
              padding: int = DEFAULT_PADDING, progress: bool = False, roughness: np.ndarray | None = None,
              metallic: np.ndarray | None = None) -> TextureBake:
    """Bake colour, displacement and normal maps of a styled mesh (and its material's, with one).

    Args:
        positions: ``[V, 3]`` float undisplaced positions in the frame the style lives in.
        normals: ``[V, 3]`` float unit vertex normals (the displacement directions).
        faces: ``[F, 3]`` int64, the mesh's faces (``layout.faces`` re-index them).
        layout: the UV layout.
        size: side of the square maps in texels.
        colors: ``[V, 3]`` float per-vertex colours in [0, 1]; displacement: ``[V]`` float along
            the normals (the ``interpolate`` bake).
        field_style: for the ``field`` bake, a function of ``[N, 3]`` float32 points (requires_grad
            set by the caller as needed) returning ``(colours [N, 3], displacement [N])``, and
            with a material ``(colours, displacement, roughness [N], metallic [N])``; None
            interpolates the vertex values.
        padding: texels of dilation beyond each chart.
        progress: show the field bake's progress over its chunks of texels (it takes minutes at 2048).
        roughness, metallic: ``[V]`` float in [0, 1], both or neither: the material at the
            vertices (the ``interpolate`` bake), which makes the bake's roughness and metallic
            maps; None bakes no material (the diffuse bake, as before there was one).

    Returns:
        :class:`TextureBake`.

    Raises:
        ValueError: a material given half, or a field that does not return one exactly when
            the vertices have one.
    """
    check_texture_size(size)
    if (roughness is None) != (metallic is None):
        raise ValueError("bake_maps takes roughness and metallic together: pass both [V] arrays or neither")
    material = roughness is not None
    seconds = {}
    start = time.perf_counter()
    uvs, copy_faces = torch.from_numpy(layout.uvs), torch.from_numpy(layout.faces)
    face_ids, bary = uv_rasterize(uvs, copy_faces, size)
    texels = (face_ids >= 0).nonzero().squeeze(1)
    seconds["rasterize"] = time.perf_counter() - start
    start = time.perf_counter()
    tangents = _tangent_frames(positions, normals, layout)
    vmap = layout.vertex_map
    copy = {"p": positions[vmap], "n": normals[vmap], "c": colors[vmap], "d": displacement[vmap], "t": tangents}
    if material:
        copy["r"], copy["m"] = np.asarray(roughness)[vmap], np.asarray(metallic)[vmap]
    hit = face_ids.index_select(0, texels)
    weights = bary.index_select(0, texels)
    corner_ids = [copy_faces[:, k].index_select(0, hit) for k in range(3)]

    def mix(name: str) -> torch.Tensor:
        table = torch.from_numpy(np.asarray(copy[name], dtype=np.float64))
        if table.dim() == 1:
            table = table[:, None]
        return sum(weights[:, k:k + 1] * table.index_select(0, corner_ids[k]) for k in range(3))

    surface_normal = torch.nn.functional.normalize(mix("n"), dim=1)
    frame = mix("t")
    tangent = frame[:, :3]
    tangent = torch.nn.functional.normalize(tangent - (tangent * surface_normal).sum(1, keepdim=True) * surface_normal,
                                            dim=1)
    sign = torch.where(frame[:, 3] < 0, -1.0, 1.0).to(torch.float64)[:, None]
    bitangent = sign * torch.linalg.cross(surface_normal, tangent)
    if field_style is None:
        color, height = mix("c"), mix("d")[:, 0]
        gradient = _face_gradients(copy["p"], copy["d"], layout.faces).index_select(0, hit)
        surface = torch.cat([mix("r"), mix("m")], 1) if material else None
    else:
        color, height, gradient, surface = _evaluate_field(field_style, mix("p").to(torch.float32), progress,
                                                           surface_normal.to(torch.float32))
        if (surface is not None) != material:
            raise ValueError(f"the field bake's style returned {'a' if surface is not None else 'no'} roughness and "
                             f"metallic, the vertices have {'one' if material else 'none'}: they must agree")
    # Bump mapping: the height field's slope along the tangent frame tilts the normal against it.
    slope_t, slope_b = (gradient * tangent).sum(1), (gradient * bitangent).sum(1)
    normal = torch.nn.functional.normalize(torch.stack([-slope_t, -slope_b, torch.ones_like(slope_t)], 1), dim=1)
    seconds["evaluate"] = time.perf_counter() - start
    start = time.perf_counter()
    # The material's two channels go after the seven of the diffuse bake, which the dilation copies
    # channel by channel: the diffuse maps come out the same with or without them.
    channels = [color.clamp(0, 1), height[:, None], normal] + ([surface.clamp(0, 1)] if material else [])
    count = 9 if material else 7
    maps = torch.zeros(size * size, count).index_copy_(0, texels, torch.cat(channels, 1).float()).T.contiguous()
    valid = torch.zeros(size * size, dtype=torch.bool)
    valid[texels] = True
    grown, reached = _dilate(maps.view(count, size, size), valid.view(size, size), padding)
    # Texels no chart reaches: black, no displacement, flat (and matte: roughness 1, metallic 0).
    empty = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] + ([1.0, 0.0] if material else [])
    grown = torch.where(reached, grown, torch.tensor(empty)[:, None, None])
    grown = grown.permute(1, 2, 0)
    normal_map = torch.nn.functional.normalize(grown[..., 4:7], dim=-1)
    seconds["dilate"] = time.perf_counter() - start
    maps_of_material = {}
    if material:
        maps_of_material = {"roughness": grown[..., 7].contiguous().numpy(),
                            "metallic": grown[..., 8].contiguous().numpy()}
    return TextureBake(layout, grown[..., :3].contiguous().numpy(), grown[..., 3].contiguous().numpy(),
                       normal_map.numpy(), valid.view(size, size).numpy(), copy["n"].astype(np.float32), tangents,
                       "interpolate" if field_style is None else "field", seconds, **maps_of_material)


def _evaluate_field(field_style, points: torch.Tensor, progress: bool = False, normals: torch.Tensor | None = None):
    """Colours ``[N, 3]``, displacement ``[N]``, its gradient ``[N, 3]`` and the material ``[N, 2]``
    (roughness, metallic; None when the style returns none), float64, in chunks that bound the
    memory of the field's autograd graph. A style whose displacement is a free offset ``[N, 3]``
    gives its part along the texels' ``normals`` ``[N, 3]`` (what the height map can carry)."""
    colors, heights, gradients, surfaces = [], [], [], []
    chunks = points.split(_FIELD_CHUNK)
    normal_chunks = [None] * len(chunks) if normals is None else normals.split(_FIELD_CHUNK)
    with progress_bar(len(chunks), description="bake: the field at every texel", units="chunks",
                      enabled=progress and len(chunks) > 1) as bar:
        for chunk, chunk_normals in zip(chunks, normal_chunks):
            chunk = chunk.detach().requires_grad_()
            chunk_colors, chunk_height, *surface = field_style(chunk)
            if chunk_height.dim() == 2:
                chunk_height = normal_component(chunk_normals.to(chunk_height), chunk_height)
            (gradient,) = torch.autograd.grad(chunk_height.sum(), chunk, allow_unused=True)
            colors.append(chunk_colors.detach().double())
            heights.append(chunk_height.detach().double())
            gradients.append(torch.zeros_like(chunk, dtype=torch.float64) if gradient is None else gradient.double())
            if surface:
                surfaces.append(torch.stack([value.detach().double().reshape(-1) for value in surface], 1))
            bar.update(1)
    surface = torch.cat(surfaces) if surfaces else None
    return torch.cat(colors), torch.cat(heights), torch.cat(gradients), surface


def _face_gradients(positions: np.ndarray, values: np.ndarray, faces: np.ndarray) -> torch.Tensor:
    """Surface gradient ``[F, 3]`` of the piecewise-linear interpolation of per-vertex ``values``."""
    p = torch.from_numpy(np.asarray(positions, dtype=np.float64))
    f = torch.from_numpy(np.asarray(faces, dtype=np.int64))
    v = torch.from_numpy(np.asarray(values, dtype=np.float64))
    a, b, c = (p.index_select(0, f[:, k]) for k in range(3))
    normal = torch.linalg.cross(b - a, c - a)
    twice_area_sq = (normal * normal).sum(1).clamp(min=1e-30)
    # grad b_i = n x (opposite edge) / |n|^2, with n the unnormalized face normal.
    grads = [torch.linalg.cross(normal, c - b), torch.linalg.cross(normal, a - c), torch.linalg.cross(normal, b - a)]
    return sum(v.index_select(0, f[:, k])[:, None] * grads[k] for k in range(3)) / twice_area_sq[:, None]
