"""A slow, readable ray-casting rasterizer in float64 numpy: the test oracle for the torch one.

It shares nothing with the rasterizer but the camera: for every pixel centre it intersects the
ray with every triangle (Moller-Trumbore) and keeps the nearest hit.
"""

from __future__ import annotations

import numpy as np

__all__ = ["reference_raycast"]


def reference_raycast(vertices: np.ndarray, faces: np.ndarray, cameras, image_size: int):
    """Nearest hit per pixel centre.

    Args:
        vertices: [V, 3] world-space positions.
        faces: [F, 3] vertex indices.
        cameras: a Cameras batch of B views.
        image_size: S.

    Returns:
        (face_ids [B, S, S] int64 with -1 for background, depth [B, S, S] float64 view-space depth
        with 0 for background, bary [B, S, S, 3] float64).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    matrices = cameras.world_to_view.double().cpu().numpy()
    fov = cameras.fov.double().cpu().numpy()
    size = image_size
    views = len(matrices)
    face_ids = np.full((views, size, size), -1, dtype=np.int64)
    depth = np.zeros((views, size, size))
    bary = np.zeros((views, size, size, 3))
    for b in range(views):
        view = vertices @ matrices[b, :3, :3].T + matrices[b, :3, 3]
        tan_half = np.tan(fov[b] / 2)
        centres = ((np.arange(size) + 0.5) * 2 / size - 1) * tan_half
        x, y = np.meshgrid(centres, -centres)  # row 0 at the top
        rays = np.stack([x, y, -np.ones_like(x)], -1).reshape(-1, 3)
        best = np.full(len(rays), np.inf)
        for face_index, (i, j, k) in enumerate(np.asarray(faces)):
            p0, p1, p2 = view[i], view[j], view[k]
            if min(-p0[2], -p1[2], -p2[2]) <= 1e-3:
                continue  # the rasterizer's near plane
            e1, e2 = p1 - p0, p2 - p0
            h = np.cross(rays, e2)
            a = h @ e1
            with np.errstate(divide="ignore", invalid="ignore"):
                f = 1.0 / a
                s = -p0  # ray origin (camera) minus p0
                u = f * (h @ s)
                q = np.cross(s, e1)
                v = f * (rays @ q)
                t = f * (q @ e2)
                hit = (np.abs(a) > 1e-15) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t < best)
                barycentric = np.stack([1 - u - v, u, v], -1)
            best[hit] = t[hit]
            flat = face_ids[b].reshape(-1)
            flat[hit] = face_index
            bary[b].reshape(-1, 3)[hit] = barycentric[hit]
        found = np.isfinite(best)
        depth[b].reshape(-1)[found] = best[found]  # ray z is -1, so t is the depth
    return face_ids, depth, bary
