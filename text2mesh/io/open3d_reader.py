"""Formats only Open3D reads (through its Assimp importer), such as FBX."""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import re
import sys
import tempfile

import numpy as np

from text2mesh.errors import MeshError
from text2mesh.io.raw import RawMesh, merge_identical_positions, polygons_from_rows

__all__ = ["open3d_reader"]


def _flush_c_stdout() -> None:
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


def _read_capturing_log(name: str):
    """Read with Open3D while capturing what its C++ side prints (it reports skipped polygons there)."""
    # deferred: Open3D takes about 2 s to import; only FBX files and the viewer need it
    import open3d as o3d  # slow to import, and only FBX files need it

    sys.stdout.flush()
    with tempfile.TemporaryFile() as log:
        saved = os.dup(1)
        os.dup2(log.fileno(), 1)
        try:
            # Open3D's Python module prints its log through sys.stdout; a plain build through fd 1.
            with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Info), \
                    contextlib.redirect_stdout(io.StringIO()) as python_log:
                mesh = o3d.io.read_triangle_mesh(name, enable_post_processing=False, print_progress=False)
        finally:
            _flush_c_stdout()  # Open3D prints through C stdio, which buffers when not a terminal
            os.dup2(saved, 1)
            os.close(saved)
        log.seek(0)
        return mesh, log.read().decode("utf-8", "replace") + python_log.getvalue()


def open3d_reader(suffix: str):
    """A reader that hands the bytes to ``open3d.io.read_triangle_mesh`` as a ``suffix`` file.

    Assimp gives every polygon corner its own vertex; corners at identical positions are merged
    (as for STL) so that the surface is connected, and the report says so.
    """

    def read(data: bytes, source: str, resolver=None) -> RawMesh:
        handle, name = tempfile.mkstemp(suffix=suffix)  # Open3D reads only from paths
        try:
            with os.fdopen(handle, "wb") as file:
                file.write(data)
            mesh, log = _read_capturing_log(name)
        finally:
            os.unlink(name)
        corners = np.asarray(mesh.vertices, dtype=np.float64)
        triangles = np.asarray(mesh.triangles, dtype=np.int64).reshape(-1, 3)
        skipped = len(re.findall(r"Skipping non-triangle", log))
        if len(corners) == 0:
            hint = " (it has only non-triangle polygons: triangulate before export)" if skipped else ""
            raise MeshError(f"{source}: Open3D could not read a triangle mesh from it{hint}; "
                            "check the file or convert it to PLY, OBJ or GLB")
        vertices, faces, kept = merge_identical_positions(corners, triangles)
        notes = [f"read through Open3D ({suffix}): merged {len(corners)} corners at identical positions "
                 f"into {len(vertices)} vertices"]
        if skipped:
            notes.append(f"Open3D skipped {skipped} groups of non-triangle polygons; triangulate the file "
                         "before export to keep them")
        colors = np.asarray(mesh.vertex_colors, np.float32)[kept] if mesh.has_vertex_colors() else None
        sizes, flat = polygons_from_rows(faces)
        return RawMesh(vertices, sizes, flat, colors, notes)

    return read
