"""The mesh formats: one entry per file extension, each with its reader and (maybe) writer."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from text2mesh.io.gltf import read_gltf, write_glb
from text2mesh.io.obj import read_obj, write_obj
from text2mesh.io.off import read_off
from text2mesh.io.open3d_reader import open3d_reader
from text2mesh.io.ply import read_ply, write_ply
from text2mesh.io.raw import RawMesh
from text2mesh.io.stl import read_stl

__all__ = ["MeshFormat", "FORMATS", "READABLE", "WRITABLE"]


@dataclass(frozen=True)
class MeshFormat:
    """A file format.

    Attributes:
        name: what messages call it.
        read: ``(data: bytes, source: str, directory: Path | None) -> RawMesh``.
        write: ``(vertices [V, 3] float, faces [F, 3] int64, colors [V, 3] float or None,
            normals [V, 3] float32) -> bytes``, or None when the format is read-only.
    """

    name: str
    read: Callable[..., RawMesh]
    write: Callable[[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray], bytes] | None = None


def _without_normals(write):
    return lambda vertices, faces, colors, normals: write(vertices, faces, colors)


FORMATS: dict[str, MeshFormat] = {
    ".obj": MeshFormat("OBJ", read_obj, _without_normals(write_obj)),
    ".ply": MeshFormat("PLY", read_ply, _without_normals(write_ply)),
    ".glb": MeshFormat("GLB", read_gltf, write_glb),
    ".gltf": MeshFormat("glTF", read_gltf),
    ".off": MeshFormat("OFF", read_off),
    ".stl": MeshFormat("STL", read_stl),
    ".fbx": MeshFormat("FBX", open3d_reader(".fbx")),
}
READABLE = tuple(FORMATS)
WRITABLE = tuple(k for k, f in FORMATS.items() if f.write is not None)
