"""UV layouts for textured copies of a mesh, unwrapped by xatlas.

A layout splits vertices along seams, so it lives beside the mesh, not in it: the mesh keeps the
input's connectivity (and the per-vertex outputs stay as they are), and the textured copy has one
vertex per (vertex, UV) pair, mapped back by :attr:`UVLayout.vertex_map`.

UV coordinates follow glTF: ``u`` to the right and ``v`` down the image, both in [0, 1], so texel
``(row, col)`` of an ``S x S`` map has its centre at ``((col + 0.5) / S, (row + 0.5) / S)``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from text2mesh.errors import ConfigError, MeshError

__all__ = ["UVLayout", "unwrap", "DEFAULT_PADDING"]

DEFAULT_PADDING = 4
"""Texels between packed charts at the map's resolution (also how far the bake dilates each chart)."""


@dataclass
class UVLayout:
    """A UV layout of a mesh.

    Attributes:
        vertex_map: ``[V']`` int64, the mesh vertex of each textured-copy vertex.
        faces: ``[F, 3]`` int64, the mesh's faces re-indexed into the textured copy (same order).
        uvs: ``[V', 2]`` float32 texture coordinates (glTF convention).
        source: what made the layout (``"xatlas"``).
        charts: number of charts (0 when unknown).
        seconds: time the unwrap took.
    """

    vertex_map: np.ndarray
    faces: np.ndarray
    uvs: np.ndarray
    source: str
    charts: int = 0
    seconds: float = 0.0


def unwrap(vertices: np.ndarray, faces: np.ndarray, resolution: int, padding: int = DEFAULT_PADDING) -> UVLayout:
    """Unwrap a triangle mesh into charts packed into one square texture with xatlas.

    Args:
        vertices: ``[V, 3]`` float positions; faces: ``[F, 3]`` int64 indices.
        resolution: side of the texture the charts are packed for, in texels.
        padding: texels left between charts at that resolution.

    Raises:
        ConfigError: xatlas is not installed. MeshError: the mesh has no faces.
    """
    try:
        # deferred: only textured outputs need the atlas generator
        import xatlas
    except ImportError:
        raise ConfigError("textures need the xatlas package: pip install xatlas (or run with --texture 0)") from None
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        raise MeshError("the mesh has no faces to unwrap")
    start = time.perf_counter()
    atlas = xatlas.Atlas()
    atlas.add_mesh(np.ascontiguousarray(vertices, dtype=np.float32), np.ascontiguousarray(faces, dtype=np.uint32))
    pack = xatlas.PackOptions()
    pack.resolution, pack.padding = int(resolution), int(padding)
    atlas.generate(pack_options=pack)
    vertex_map, indices, uvs = atlas[0]
    # xatlas scales u and v to [0, 1] by the atlas's own width and height; the square map keeps
    # the charts' proportions only if both are scaled by the larger side.
    width, height = atlas.width, atlas.height
    side = max(width, height)
    uvs = uvs.astype(np.float64) * np.array([width / side, height / side])
    return UVLayout(vertex_map.astype(np.int64), indices.astype(np.int64), uvs.astype(np.float32), "xatlas",
                    int(atlas.chart_count), time.perf_counter() - start)
