"""Non-differentiable renders by Open3D ray casting (Embree, CPU), laid out like the torch renderer.

Rays leave the camera through the same pixel centres as the rasterizer samples; hits become
:class:`~text2mesh.pipeline.render.rasterizer.Fragments` and are shaded by the same
:func:`~text2mesh.pipeline.render.shading.shade`, so the two renderers differ only in how they find the
visible surface. It serves the anchor-view search and is the rasterizer's test oracle.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
import torch

from text2mesh.errors import ConfigError, MeshError
from text2mesh.pipeline.render.cameras import Cameras
from text2mesh.pipeline.render.rasterizer import Fragments
from text2mesh.pipeline.render.lights import LightRig
from text2mesh.pipeline.render.shading import Material, Render, shade

__all__ = ["raycast_render", "raycast_fragments"]


def _as_arrays(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    vertices = vertices.detach().cpu().numpy() if isinstance(vertices, torch.Tensor) else np.asarray(vertices)
    faces = faces.detach().cpu().numpy() if isinstance(faces, torch.Tensor) else np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or not np.issubdtype(vertices.dtype, np.number):
        raise MeshError(f"vertices must be a numeric array of shape [V, 3], got shape {list(vertices.shape)}")
    if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
        raise MeshError(f"faces must be an integer array of shape [F, 3], got shape {list(faces.shape)}")
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise MeshError(f"faces index vertices outside 0..{len(vertices) - 1}; fix the face list")
    if not np.isfinite(vertices).all():
        raise MeshError("vertices contain NaN or infinite coordinates")
    return np.ascontiguousarray(vertices, dtype=np.float32), np.ascontiguousarray(faces, dtype=np.uint32)


def raycast_fragments(vertices, faces, cameras: Cameras, image_size: int) -> Fragments:
    """Cast one ray per pixel centre and report the first hit as :class:`Fragments`.

    Args:
        vertices: ``[V, 3]`` float array or tensor, world space.
        faces: ``[F, 3]`` integer array or tensor.
        cameras: ``B`` cameras.
        image_size: side ``S`` of the square images.

    Returns:
        :class:`Fragments` on the CPU (float32, no gradients); ``depth`` is the view-space depth,
        as the rasterizer's.

    Raises:
        MeshError: on malformed vertices or faces.
        ConfigError: on an invalid image size or cameras.
    """
    if not isinstance(cameras, Cameras):
        raise ConfigError("cameras must be a Cameras object; make one with look_at_cameras(...)")
    if isinstance(image_size, bool) or not isinstance(image_size, int) or not 1 <= image_size <= 8192:
        raise ConfigError(f"image size must be an integer number of pixels in 1..8192, got {image_size!r}")
    vertex_array, face_array = _as_arrays(vertices, faces)
    cameras = cameras.to("cpu")
    size = image_size
    scene = o3d.t.geometry.RaycastingScene()
    if len(face_array):
        scene.add_triangles(o3d.core.Tensor(vertex_array), o3d.core.Tensor(face_array))
    # View-space directions with z = -1, so the ray parameter t is the view-space depth.
    directions = cameras.pixel_rays(size)  # [B, S, S, 3]
    rotation = cameras.world_to_view[:, :3, :3].float()
    world = torch.einsum("bhwi,bij->bhwj", directions, rotation)
    origins = cameras.eye.float()[:, None, None].expand_as(world)
    rays = torch.cat([origins, world], -1).numpy()
    hits = scene.cast_rays(o3d.core.Tensor(np.ascontiguousarray(rays, dtype=np.float32)))
    t_hit = torch.from_numpy(hits["t_hit"].numpy().copy())
    primitive = torch.from_numpy(hits["primitive_ids"].numpy().astype(np.int64))
    uv = torch.from_numpy(hits["primitive_uvs"].numpy().copy())
    mask = torch.isfinite(t_hit)
    face_ids = torch.where(mask, primitive, -1)
    depth = torch.where(mask, t_hit, 0.0)
    bary = torch.stack([1 - uv[..., 0] - uv[..., 1], uv[..., 0], uv[..., 1]], -1) * mask[..., None]
    pixels = mask.reshape(-1).nonzero().squeeze(1)
    return Fragments(face_ids, mask, pixels, depth=depth, bary=bary, foreground_bary=bary.reshape(-1, 3)[pixels])


def raycast_render(vertices, faces, cameras: Cameras, image_size: int, colors=None, background=(1.0, 1.0, 1.0),
                   *, smooth_normals: bool = False, material: Material | None = None,
                   lights: LightRig | None = None) -> Render:
    """Render like :func:`~text2mesh.pipeline.render.shading.render`, finding visibility by ray casting.

    Args:
        vertices: ``[V, 3]`` float numpy array or tensor, world space.
        faces: ``[F, 3]`` integer numpy array or tensor.
        cameras: ``B`` cameras.
        image_size: side ``S`` of the square images.
        colors: ``[V, 3]`` float albedo in [0, 1] (array or tensor), or None for plain gray.
        background: three floats in [0, 1].
        smooth_normals: interpolated vertex normals instead of flat face normals.
        material, lights: a material's per-vertex roughness and metallic (CPU tensors) and the rig it
            is shaded under (None: the studio rig), as :func:`~text2mesh.pipeline.render.shading.shade`.

    Returns:
        :class:`Render` of CPU float32 tensors without gradients.
    """
    fragments = raycast_fragments(vertices, faces, cameras, image_size)
    vertex_array, face_array = _as_arrays(vertices, faces)
    vertex_tensor = torch.from_numpy(vertex_array)
    face_tensor = torch.from_numpy(face_array.astype(np.int64))
    if colors is not None:
        colors = torch.as_tensor(np.asarray(colors.detach().cpu() if isinstance(colors, torch.Tensor) else colors),
                                 dtype=torch.float32)
    with torch.no_grad():
        return shade(fragments, vertex_tensor, face_tensor, cameras.to("cpu"), colors, background,
                     smooth_normals=smooth_normals, material=material, lights=lights)
