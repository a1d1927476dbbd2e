"""Previews: a mesh fitted in view and rendered from its anchor or around it.

The one way render.png, turntable.gif, ``apply``'s render, the morph frames and the textured copy's
check render are made: the mesh framed whole with a margin (:func:`~text2mesh.pipeline.render.cameras.fit_in_view`),
the default camera, the training renderer's shading (a material's under the fixed studio rig).
"""

from __future__ import annotations

import torch

from text2mesh.pipeline.render.cameras import Cameras, fit_in_view, look_at_cameras
from text2mesh.pipeline.render.shading import Material, render
from text2mesh.pipeline.render.views import Views, turntable_views

__all__ = ["anchor_cameras", "anchor_preview", "previews", "PREVIEW_BATCH"]

PREVIEW_BATCH = 6
"""Views rendered together (bounds the rasterizer's memory on a long turntable)."""


def anchor_cameras(anchor: tuple[float, float], device=None) -> Cameras:
    """The one camera of a preview, looking from ``anchor`` (azimuth, elevation in degrees)."""
    views = turntable_views(anchor, 1)
    return look_at_cameras(views.azimuth, views.elevation, device=device)


def previews(vertices: torch.Tensor, faces: torch.Tensor, colors: torch.Tensor | None, views: Views, size: int,
             background=(1.0, 1.0, 1.0), *, fit: bool = True, material: Material | None = None) -> torch.Tensor:
    """``[N, S, S, 3]`` float renders (CPU) of a mesh from each of ``views``, without gradients.

    Args:
        vertices: [V, 3] float; faces: [F, 3] int64; colors: [V, 3] float in [0, 1], or None for gray.
        views: the N views; size: S, the side in pixels; background: RGB in [0, 1].
        fit: frame the mesh with :func:`fit_in_view` first (False: the vertices are framed already,
            e.g. several meshes framed alike).
        material: the vertices' roughness and metallic (``colors`` their base colour), shaded under
            the studio rig; None: the diffuse shading.
    """
    with torch.no_grad():
        framed = fit_in_view(vertices) if fit else vertices
        images = []
        for start in range(0, len(views.azimuth), PREVIEW_BATCH):
            part = slice(start, start + PREVIEW_BATCH)
            cameras = look_at_cameras(views.azimuth[part], views.elevation[part], device=vertices.device)
            images.append(render(framed, faces, cameras, size, colors, background, material=material).image.cpu())
    return torch.cat(images)


def anchor_preview(vertices: torch.Tensor, faces: torch.Tensor, colors: torch.Tensor | None,
                   anchor: tuple[float, float], size: int, background=(1.0, 1.0, 1.0), *,
                   fit: bool = True, material: Material | None = None) -> torch.Tensor:
    """``[S, S, 3]`` float render of :func:`previews` from the anchor alone (render.png)."""
    return previews(vertices, faces, colors, turntable_views(anchor, 1), size, background, fit=fit,
                    material=material)[0]
