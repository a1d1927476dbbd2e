"""Formats only Open3D reads (through its Assimp importer), such as FBX."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from text2mesh.errors import MeshError
from text2mesh.io.raw import RawMesh, polygons_from_rows

__all__ = ["open3d_reader"]


def open3d_reader(suffix: str):
    """A reader that hands the bytes to ``open3d.io.read_triangle_mesh`` as a ``suffix`` file."""

    def read(data: bytes, source: str, directory: Path | None = None) -> RawMesh:
        import open3d as o3d

        # Open3D reads only from paths; a temporary copy also serves streams.
        handle, name = tempfile.mkstemp(suffix=suffix, dir=directory if directory and os.access(directory, os.W_OK) else None)
        try:
            with os.fdopen(handle, "wb") as file:
                file.write(data)
            with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
                mesh = o3d.io.read_triangle_mesh(name, enable_post_processing=False, print_progress=False)
        finally:
            os.unlink(name)
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        if len(vertices) == 0:
            raise MeshError(f"{source}: Open3D could not read a mesh from it; check the file or convert it to PLY or OBJ")
        sizes, corners = polygons_from_rows(np.asarray(mesh.triangles, dtype=np.int64).reshape(-1, 3))
        colors = np.asarray(mesh.vertex_colors, dtype=np.float32) if mesh.has_vertex_colors() else None
        return RawMesh(vertices, sizes, corners, colors, [f"read through Open3D ({suffix})"])

    return read
