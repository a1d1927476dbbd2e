"""The diffuse shading as it was before materials (commit 05ae270), frozen: the oracle that keeps
``shade(..., material=None)`` bit for bit the reference recipe.

The arithmetic is that commit's, operation for operation, so ``torch.equal`` holds; only the
per-pixel geometry (which the rasterizer owns) and the background parsing come from the module.
"""

from __future__ import annotations

import torch

from text2mesh.pipeline.render.fragments import corner_values, cross, dot, fragment_corner_ids, mix
from text2mesh.pipeline.render.shading import GRAY, _background, _geometry

__all__ = ["reference_shade"]

_SH_BAND0 = 0.28209479177387814
_SH_BAND1 = 0.4886025119029199


def _normal_sum(geometry, vertices, faces, cameras, fragments, smooth):
    corner, (edge1, edge2) = geometry.corner, geometry.edges
    face_normal = cross(edge1, edge2)
    towards = torch.where(dot(corner, face_normal) > 0, -1.0, 1.0).to(corner[0].dtype)
    if smooth:
        corners = vertices[..., faces, :]
        area_normals = torch.linalg.cross(corners[..., 1, :] - corners[..., 0, :], corners[..., 2, :] - corners[..., 0, :])
        vertex_normals = torch.zeros_like(vertices).index_add_(-2, faces.reshape(-1),
                                                               area_normals.repeat_interleave(3, -2))
        world = mix(geometry.bary, corner_values(vertex_normals, fragments, faces))
        rotation = cameras.world_to_view[:, :3, :3].to(world.dtype).index_select(0, geometry.batch)
        normal = torch.bmm(rotation, world[:, :, None]).squeeze(2).unbind(1)
    else:
        normal = face_normal
    return (normal[0] + normal[1] + normal[2]) * (towards / dot(normal, normal).sqrt().clamp(min=1e-20))


def _planar_albedo(colors, fragments, faces, geometry):
    corner_ids, batch = fragment_corner_ids(fragments, faces)
    if colors.dim() == 3:
        table, offset = colors.permute(2, 0, 1).reshape(3, -1), batch * colors.shape[1]
        corner_ids = tuple(ids + offset for ids in corner_ids)
    else:
        table = colors.T.contiguous()
    b0, b1, b2 = (weight.to(colors.dtype)[None] for weight in geometry.bary)
    c0, c1, c2 = (table.index_select(1, ids) for ids in corner_ids)
    return b0 * c0 + b1 * c1 + b2 * c2


def reference_shade(fragments, vertices, faces, cameras, colors=None, background=(1.0, 1.0, 1.0), *,
                    smooth_normals=False) -> torch.Tensor:
    """The ``[B, S, S, 3]`` image the pre-material ``shade`` made (no caches: always recomputed)."""
    dtype = vertices.dtype if colors is None else torch.promote_types(vertices.dtype, colors.dtype)
    colour_bg = _background(background, dtype, vertices.device)
    views, size = fragments.face_ids.shape[0], fragments.image_size
    pixels = fragments.foreground_pixels
    geometry = _geometry(fragments, vertices, faces, cameras)
    normal_sum = _normal_sum(geometry, vertices, faces, cameras, fragments, smooth_normals)
    light = (_SH_BAND0 + _SH_BAND1 * normal_sum).to(dtype)[:, None].view(-1)
    if colors is None:
        rgb = (GRAY * light).clamp(0, 1).expand(3, -1)
    else:
        rgb = (_planar_albedo(colors.to(dtype), fragments, faces, geometry) * light).clamp(0, 1)
    channels = (pixels[None] * 3 + torch.arange(3, device=pixels.device)[:, None]).view(-1)
    image = colour_bg.repeat(views * size * size).scatter(0, channels, rgb.reshape(-1))
    return image.view(views, size, size, 3)
