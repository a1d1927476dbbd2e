"""Screenshots without any window system: Open3D ray casting of the view the window would show."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from text2mesh.errors import ConfigError
from text2mesh.io.colors import GRAY
from text2mesh.io.images import save_png
from text2mesh.pipeline.anchor.report import check_output_path
from text2mesh.pipeline.anchor.search import candidate_cameras
from text2mesh.pipeline.render.cameras import fit_in_view
from text2mesh.pipeline.render.raycast import raycast_fragments, raycast_render
from text2mesh.pipeline.viewer.scene import load_scene, paint, read_textured, sample_texture, shown_material
from text2mesh.pipeline.viewer.target import DEFAULT_VIEW, ViewOptions, ViewTarget

__all__ = ["offscreen_screenshot"]

def offscreen_screenshot(target: ViewTarget, options: ViewOptions, path, *, azimuth: float | None = None,
                         elevation: float | None = None) -> Path:
    """Render the view without any window system (Open3D raycasting) and save it as PNG.

    The result (and the original beside it, when asked) is framed as the stylize previews are
    (:func:`~text2mesh.pipeline.render.cameras.fit_in_view`) and seen by the stylize loop's camera from
    the given angles (degrees); by default from the run's anchor, else azimuth 90, elevation 20.

    Args:
        target: the meshes to show.
        options: colour mode, original mesh on/off, image size.
        path: the .png file to write.
        azimuth: camera azimuth in degrees.
        elevation: camera elevation in degrees.
    """
    path = check_output_path(path, (".png",), "--screenshot")
    default = target.anchor or DEFAULT_VIEW
    azimuth = default[0] if azimuth is None else azimuth
    elevation = default[1] if elevation is None else elevation
    width, height = options.size
    cameras = candidate_cameras(np.array([azimuth]), np.array([elevation]))
    if options.textured:
        image = _textured_screenshot(target, cameras, max(width, height))
        top, left = (image.shape[0] - height) // 2, (image.shape[1] - width) // 2
        return save_png(path, image[top : top + height, left : left + width])
    scene = load_scene(target)
    paint(scene, options.gray)
    parts = [scene.result]
    if options.show_original and scene.original is not None:
        parts.append(scene.original)
    vertices, faces, colors, offset = [], [], [], 0
    for part in parts:
        vertices.append(np.asarray(part.vertices))
        faces.append(np.asarray(part.triangles) + offset)
        colors.append(np.asarray(part.vertex_colors) if part.has_vertex_colors() else np.full_like(vertices[-1], GRAY))
        offset += len(vertices[-1])
    vertices = fit_in_view(torch.as_tensor(np.concatenate(vertices), dtype=torch.float64)).numpy()
    rendered = raycast_render(
        vertices.astype(np.float32),
        np.concatenate(faces).astype(np.int64),
        cameras,
        max(width, height),
        colors=np.concatenate(colors).astype(np.float32),
        material=None if options.gray else shown_material(scene, len(parts) > 1),
    )
    image = rendered.image[0].numpy()
    top, left = (image.shape[0] - height) // 2, (image.shape[1] - width) // 2
    return save_png(path, image[top : top + height, left : left + width])


def _textured_screenshot(target: ViewTarget, cameras, side: int) -> np.ndarray:
    """``[side, side, 3]`` raycast of the textured copy: the gray shading times the sampled texture."""
    if target.textured_path is None:
        raise ConfigError("--textured: this view has no mesh_textured.obj; bake the run first (cli.py bake RUN)")
    textured = read_textured(target.textured_path, target.up)
    vertices = fit_in_view(torch.as_tensor(textured.vertices)).numpy().astype(np.float32)
    fragments = raycast_fragments(vertices, textured.faces, cameras, side)
    shaded = raycast_render(vertices, textured.faces, cameras, side).image[0].numpy()
    pixels = fragments.foreground_pixels.numpy()
    faces = fragments.face_ids.reshape(-1).numpy()[pixels]
    uvs = (fragments.foreground_bary.numpy()[:, :, None] * textured.corner_uvs[faces]).sum(1)
    image = shaded.reshape(-1, 3).copy()
    image[pixels] = np.clip(shaded.reshape(-1, 3)[pixels] / GRAY * sample_texture(textured.texture, uvs), 0, 1)
    return image.reshape(side, side, 3)
