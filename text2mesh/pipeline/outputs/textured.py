"""Textured copies of a styled mesh: unwrap, bake, and write GLB, OBJ + MTL and the maps.

The textured copy is the *undisplaced* mesh (the input, or ``apply``'s target) in the input file's
frame, with UVs: its base colour texture holds the style's colours, its normal map the relief the
displacement makes (so the plain mesh with the normal map looks like the stylized one), and the
16-bit displacement map, with a displacement modifier, moves it into the stylized shape. A style
with a material (``--material pbr``) also bakes roughness and metallic maps: the GLB's
``metallicRoughnessTexture`` (glTF's packing, G roughness and B metallic) and, for the OBJ, the
MTL PBR extension's ``map_Pr`` and ``map_Pm`` (one grayscale map each).
"""

from __future__ import annotations

import io as _bytes_io
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image, PngImagePlugin

from text2mesh.io.colors import GRAY
from text2mesh.io.files import atomic_write
from text2mesh.io.images import save_png, to_uint8
from text2mesh.io.mesh import Mesh, Normalization
from text2mesh.io.uv import DEFAULT_PADDING, unwrap
from text2mesh.io.writers import write_textured_glb, write_textured_obj
from text2mesh.pipeline.field.displacement import normal_component
from text2mesh.pipeline.outputs.texture_bake import TextureBake, bake_maps
from text2mesh.pipeline.render.cameras import fit_in_view
from text2mesh.pipeline.render.lights import studio_rig
from text2mesh.pipeline.render.pbr import linear_to_srgb, radiance, srgb_to_linear
from text2mesh.pipeline.render.preview import anchor_cameras
from text2mesh.pipeline.render.rasterizer import interpolate, rasterize
from text2mesh.pipeline.render.shading import render
from text2mesh.pipeline.run.folders import TexturedCopy
from text2mesh.pipeline.settings.stylize import BAKE_MODES, check_texture_size

__all__ = ["TexturedResult", "bake_styled", "write_textured", "render_textured", "texture_style"]

_log = logging.getLogger(__name__)

@dataclass
class TexturedResult:
    """What :func:`write_textured` wrote, and the record ``config.json`` keeps of it.

    Attributes:
        files: the written paths.
        record: size, bake mode, charts, the displacement map's ``midlevel`` and ``strength``
            (file units: ``displacement = (value - midlevel) * strength`` along the normal, with
            ``value`` in [0, 1]), with a material its mean ``{"roughness", "metallic"}`` over the
            charts (the MTL's ``Pr`` and ``Pm``; no ``"material"`` key without one), and the
            seconds each stage took.
    """

    files: list[Path]
    record: dict


UNWRAP_SECONDS_PER_FACE = 1e-3
"""The slowest xatlas unwrap time per face measured on a 2-core CPU, for the bound said before a long
unwrap (xatlas reports no progress). It depends on the charts more than on the faces: 0.05 ms a face
for procedural tori of 5k-80k faces, 0.74 ms for a 50k-face vase, 0.97 ms for a 268k-face scan."""


def bake_styled(positions: np.ndarray, normals: np.ndarray, faces: np.ndarray, *, colors: np.ndarray,
                displacement: np.ndarray, size: int, mode: str, field_style=None,
                progress: bool = False, roughness: np.ndarray | None = None,
                metallic: np.ndarray | None = None) -> TextureBake:
    """Unwrap the undisplaced mesh and bake its style (see :func:`~text2mesh.pipeline.outputs.texture_bake.bake_maps`).

    Args:
        positions: ``[V, 3]`` undisplaced positions in the style field's frame; normals ``[V, 3]``.
        faces: ``[F, 3]``; colors ``[V, 3]`` and displacement ``[V]``: the style at the vertices.
        size: side of the maps; mode: one of :data:`BAKE_MODES`.
        field_style: ``points [N, 3] -> (colours, displacement)``, with a material
            ``(colours, displacement, roughness, metallic)``, needed for ``mode="field"``.
        progress: show the field bake's progress.
        roughness, metallic: ``[V]`` in [0, 1], both or neither: the material at the vertices.
    """
    check_texture_size(size)
    if mode not in BAKE_MODES:
        raise ValueError(f"unknown bake mode {mode!r}")
    estimate = len(faces) * UNWRAP_SECONDS_PER_FACE
    about = f" (up to about {estimate:.0f} s; --texture 0 makes no textured copy)" if estimate >= 5 else ""
    _log.info(f"unwrapping {len(faces)} faces with xatlas for the {size} x {size} texture maps{about}")
    layout = unwrap(positions, faces, size, DEFAULT_PADDING)
    _log.info(f"unwrapped into {layout.charts} charts in {layout.seconds:.1f} s; baking the maps ({mode})")
    return bake_maps(positions, normals, faces, layout, size=size, colors=colors, displacement=displacement,
                     field_style=field_style if mode == "field" else None, progress=progress,
                     roughness=roughness, metallic=metallic)


def _png(image: np.ndarray, text: dict[str, str] | None = None) -> bytes:
    info = PngImagePlugin.PngInfo()
    for key, value in (text or {}).items():
        info.add_text(key, value)
    stream = _bytes_io.BytesIO()
    Image.fromarray(image).save(stream, format="PNG", pnginfo=info)
    return stream.getvalue()


def write_textured(copy: TexturedCopy, bake: TextureBake, positions: np.ndarray,
                   normalization: Normalization) -> TexturedResult:
    """Write the textured copy and its maps (atomically, file by file).

    With a material (``bake.has_material``) it also writes the glTF-packed metallic-roughness map,
    which the GLB embeds as its ``metallicRoughnessTexture`` (both factors 1), and the roughness and
    metallic maps the MTL names (``map_Pr``, ``map_Pm``, with ``Pr``/``Pm`` the means). Without one,
    every file is exactly the diffuse copy's, and material maps an earlier copy left are removed.

    Args:
        copy: the folder's textured copy (:attr:`~text2mesh.pipeline.run.folders.RunFolder.textured`).
        bake: from :func:`bake_styled`.
        positions: ``[V, 3]`` undisplaced positions in the field's frame (as baked).
        normalization: maps that frame to the input file's (the run's source normalization).
    """
    layout = bake.layout
    vertices = normalization.to_original(positions[layout.vertex_map]).astype(np.float32)
    limit = float(np.abs(bake.displacement).max())
    strength = 2 * max(limit, 1e-12) * normalization.scale  # file units over the 16-bit range
    height = np.round((bake.displacement * normalization.scale / strength + 0.5) * 65535)
    height = np.clip(height, 0, 65535).astype(np.uint16)
    metadata = {"text2mesh:displacement_midlevel": "0.5", "text2mesh:displacement_strength": f"{strength:.9g}",
                "text2mesh:units": "input file units along the vertex normal"}
    maps = {"color": _png(to_uint8(bake.color)), "normal": _png(to_uint8(bake.normal * 0.5 + 0.5)),
            "displacement": _png(height, metadata)}
    written = [(copy.color, maps["color"]), (copy.normal, maps["normal"]), (copy.displacement, maps["displacement"])]
    statements = {"map_Kd": copy.color.name, "norm": copy.normal.name, "map_Bump": copy.normal.name,
                  "disp": copy.displacement.name}
    values, material = None, None
    if bake.has_material:
        material = _material_maps(bake)
        written += [(copy.metallic_roughness, material["packed"]), (copy.roughness, material["roughness"]),
                    (copy.metallic, material["metallic"])]
        statements.update({"map_Pr": copy.roughness.name, "map_Pm": copy.metallic.name})
        values = {"Pr": material["means"]["roughness"], "Pm": material["means"]["metallic"]}
    glb = write_textured_glb(vertices, layout.faces, layout.uvs,
                             normals=bake.normals, tangents=bake.tangents, color_png=maps["color"],
                             normal_png=maps["normal"],
                             metallic_roughness_png=None if material is None else material["packed"])
    # the OBJ names its library and maps by their file names: they lie beside it
    obj, mtl = write_textured_obj(vertices, layout.faces, layout.uvs, bake.normals, copy.mtl.name, statements, values)
    files = []
    for path, data in (*written, (copy.glb, glb), (copy.obj, obj), (copy.mtl, mtl)):
        with atomic_write(path) as stream:
            stream.write(data)
        files.append(path)
    if material is None:  # a diffuse copy over one with a material: no stale material maps beside it
        for path in copy.material_maps:
            path.unlink(missing_ok=True)
    record = {"size": int(bake.color.shape[0]), "bake": bake.mode, "charts": layout.charts,
              "uv_source": layout.source, "vertices": int(len(layout.vertex_map)),
              "displacement": {"midlevel": 0.5, "strength": strength},
              **({} if material is None else {"material": material["means"]}),
              "seconds": {"unwrap": round(layout.seconds, 3), **{k: round(v, 3) for k, v in bake.seconds.items()}}}
    return TexturedResult(files, record)


def _material_maps(bake: TextureBake) -> dict:
    """The material's PNG files and its means over the charts' texels.

    Returns:
        ``{"packed": bytes, "roughness": bytes, "metallic": bytes, "means": {"roughness", "metallic"}}``:
        the glTF packing (R unused, 255; G roughness; B metallic: linear values, which glTF says
        these channels hold, so no sRGB curve), and each map alone as 8-bit grayscale for the MTL.
    """
    roughness, metallic = to_uint8(bake.roughness), to_uint8(bake.metallic)
    packed = np.stack([np.full_like(roughness, 255), roughness, metallic], -1)
    # the gutter's dilated copies and the empty texels are no surface: the means are over the charts
    inside = bake.coverage if bake.coverage.any() else np.ones_like(bake.coverage)
    means = {name: float(np.mean(values[inside], dtype=np.float64))
             for name, values in (("roughness", bake.roughness), ("metallic", bake.metallic))}
    return {"packed": _png(packed), "roughness": _png(roughness), "metallic": _png(metallic), "means": means}


def _sampled(maps: list[np.ndarray], uv: torch.Tensor) -> torch.Tensor:
    """``[S, S, C]`` the maps (each ``[T, T]`` or ``[T, T, c]``) bilinearly sampled at the pixels' UVs ``[1, S, S, 2]``."""
    stacked = np.concatenate([m[..., None] if m.ndim == 2 else m for m in maps], axis=-1)
    texture = torch.from_numpy(np.ascontiguousarray(stacked, dtype=np.float32)).permute(2, 0, 1)[None]
    return torch.nn.functional.grid_sample(texture, uv * 2 - 1, mode="bilinear", align_corners=False)[0].permute(1, 2, 0)


def _material_shading(values: torch.Tensor, vertices: torch.Tensor, faces: torch.Tensor, cameras,
                      fragments) -> torch.Tensor:
    """``[S, S, 3]`` sRGB of base colour, roughness, metallic ``values`` [S, S, 5] per pixel, shaded under the
    studio rig with the faces' flat normals turned to the camera, as the renderer shades a material."""
    rotation, shift = cameras.world_to_view[0, :3, :3], cameras.world_to_view[0, :3, 3]
    view_vertices = vertices @ rotation.T + shift
    corners = view_vertices[faces]
    face_normals = torch.linalg.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    ids = fragments.face_ids[0].clamp(min=0)
    points = interpolate(view_vertices, faces, fragments)[0]  # [S, S, 3]; the camera is the origin
    normals = face_normals[ids]
    normals = torch.where(((normals * points).sum(-1, keepdim=True) > 0), -normals, normals)
    linear = radiance(srgb_to_linear(values[..., :3]), values[..., 3], values[..., 4], normals, -points, studio_rig())
    return linear_to_srgb(linear.clamp(0, 1))


def render_textured(bake: TextureBake, positions: np.ndarray, anchor: tuple[float, float], size: int,
                    background=(1.0, 1.0, 1.0)) -> torch.Tensor:
    """``[S, S, 3]`` render of the textured copy from the anchor, the texture sampled per pixel.

    The renderer's own shading: its light over the plain gray mesh, divided by the gray albedo,
    times the texture's colour bilinearly sampled at each pixel's interpolated UV. With material
    maps, the sampled base colour, roughness and metallic are shaded as the renderer shades a
    material, under the studio rig.
    """
    layout = bake.layout
    vertices = fit_in_view(torch.from_numpy(positions[layout.vertex_map].astype(np.float32)))
    faces = torch.from_numpy(layout.faces)
    cameras = anchor_cameras(anchor)
    with torch.no_grad():
        fragments = rasterize(vertices, faces, cameras, size)
        uv = interpolate(torch.from_numpy(layout.uvs), faces, fragments)  # [1, S, S, 2]
        mask = fragments.mask[0, ..., None]
        if bake.has_material:
            values = _sampled([bake.color, bake.roughness, bake.metallic], uv)
            shaded = _material_shading(values, vertices, faces, cameras, fragments)
        else:
            light = render(vertices, faces, cameras, size, None, background).image / GRAY
            shaded = (light[0] * _sampled([bake.color], uv)).clamp(0, 1)
        image = torch.where(mask, shaded, torch.tensor(background, dtype=torch.float32))
    return image


def texture_style(copy: TexturedCopy, mesh: Mesh, normalization: Normalization, model, *, iteration: int, color_only: bool,
                  size: int, mode: str, anchor: tuple[float, float], background=(1.0, 1.0, 1.0),
                  preview_size: int = 512, progress: bool = True) -> TexturedResult:
    """Bake a style field on ``mesh`` and write the textured files and ``render_textured.png``.

    Args:
        copy: the folder's textured copy, to write.
        mesh: the undisplaced mesh (any normalization).
        normalization: the style field's frame (the run's source normalization).
        model: the style field, ``model(points, iteration)``; color_only: its displacement is unused.
        size, mode: the maps' side and the bake mode.
        anchor, background: the run's anchor view and background, for the check render.
        progress: show the progress of the long steps.
    """
    positions = normalization.to_normalized(mesh.normalization.to_original(mesh.vertices)).astype(np.float32)
    device = next(model.parameters()).device  # the field stays where it is (the run goes on with it)

    def field_style(points: torch.Tensor):
        style = model(points.to(device), iteration)
        moved = torch.zeros(len(points), device=device) if color_only else style.displacement
        material = (style.roughness.cpu(), style.metallic.cpu()) if style.has_material else ()
        return style.colors.cpu(), moved.cpu(), *material

    with torch.no_grad():
        groups = mesh.shading_groups()  # split seam copies: exactly their group's style, as in training
        colors, displacement, *material = (value.numpy().astype(np.float32)[groups]
                                           for value in field_style(torch.from_numpy(positions)))
    normals = np.asarray(mesh.normals, np.float32)
    if displacement.ndim == 2:  # a free offset (--displacement free): the height map carries its normal part
        displacement = normal_component(torch.from_numpy(normals), torch.from_numpy(displacement)).numpy()
    roughness, metallic = material or (None, None)
    with torch.enable_grad():
        bake = bake_styled(positions, normals, np.asarray(mesh.faces), colors=colors,
                           displacement=displacement, size=size, mode=mode, field_style=field_style, progress=progress,
                           roughness=roughness, metallic=metallic)
    result = write_textured(copy, bake, positions, normalization)
    result.files.append(save_png(copy.render,
                                 render_textured(bake, positions, anchor, preview_size, background)))
    return result


