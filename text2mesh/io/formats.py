"""The mesh formats: one entry per file extension, each with its reader and (maybe) writer.

An archive (.zip, .tar.gz, .tgz, .tar.bz2) is read member by member, each by its own extension,
and the meshes are merged; a single compressed file (``mesh.obj.bz2``, ``mesh.ply.gz``) is read
as what its inner extension says.
"""

from __future__ import annotations

import bz2
import gzip
import io
import re
import zlib
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Callable

import numpy as np
from trimesh.resolvers import ZipResolver
from trimesh.util import decompress

from text2mesh.errors import MeshError
from text2mesh.io.obj import read_obj
from text2mesh.io.off import read_off
from text2mesh.io.open3d_reader import open3d_reader
from text2mesh.io.ply import read_ply
from text2mesh.io.raw import RawMesh, concatenate
from text2mesh.io.scenes import damaged, read_collada, read_gltf, read_stl, scene_reader
from text2mesh.io.writers import write_glb, write_obj, write_ply

__all__ = ["MeshFormat", "FORMATS", "READABLE", "WRITABLE", "COMPRESSIONS", "format_of", "read_file", "file_up", "declared_up"]


@dataclass(frozen=True)
class MeshFormat:
    """A file format.

    Attributes:
        name: what messages call it.
        read: ``(data: bytes, source: str, resolver) -> RawMesh``; ``resolver`` finds the files
            a file refers to (a trimesh resolver, or None for a stream).
        write: ``(vertices [V, 3] float, faces [F, 3] int64, colors [V, 3] float or None,
            normals [V, 3] float32) -> bytes``, or None when the format is read-only.
        archive: the file holds other mesh files.
        up: the axis the format calls up by convention or by its specification (glTF: +y by
            its specification, 3MF: +z by its specification, STL: +z by the convention of the
            3D printing tools that write it; Collada files declare theirs, see :func:`declared_up`).
    """

    name: str
    read: Callable[..., RawMesh]
    write: Callable[[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray], bytes] | None = None
    archive: bool = False
    up: str = "+y"


def _without_normals(write):
    return lambda vertices, faces, colors, normals: write(vertices, faces, colors)


def _archive_reader(kind: str, name: str):
    def read(data: bytes, source: str, resolver=None) -> RawMesh:
        try:
            members = decompress(io.BytesIO(data), kind)
        except Exception as error:  # zipfile, tarfile and the decompressors each raise their own
            raise damaged(source, name, error) from None
        parts, sources = [], []
        for member, stream in members.items():
            suffix, compression = format_of(member)
            path = PurePosixPath(member)
            # Textures, materials and buffers are read through the resolver; macOS adds "._" copies.
            if compression or suffix not in FORMATS or FORMATS[suffix].archive or path.name.startswith("._"):
                continue
            folder = str(path.parent) if str(path.parent) != "." else None
            inner = ZipResolver(members).namespaced(folder) if folder else ZipResolver(members)
            stream.seek(0)
            sources.append(f"{source}:{member}")
            parts.append(FORMATS[suffix].read(stream.read(), sources[-1], inner))
        if not parts:
            raise MeshError(f"{source}: the archive holds no mesh file ({', '.join(_SINGLE)}); check what it contains")
        return concatenate(parts, sources)

    return read


FORMATS: dict[str, MeshFormat] = {
    ".obj": MeshFormat("OBJ", read_obj, _without_normals(write_obj)),
    ".ply": MeshFormat("PLY", read_ply, _without_normals(write_ply)),
    ".glb": MeshFormat("GLB", read_gltf, write_glb),
    ".gltf": MeshFormat("glTF", read_gltf),
    ".off": MeshFormat("OFF", read_off),
    ".stl": MeshFormat("STL", read_stl, up="+z"),
    ".dae": MeshFormat("Collada", read_collada),
    ".3mf": MeshFormat("3MF", scene_reader("3mf", "3MF"), up="+z"),
    ".3dxml": MeshFormat("3DXML", scene_reader("3dxml", "3DXML")),
    ".xaml": MeshFormat("XAML", scene_reader("xaml", "XAML")),
    ".fbx": MeshFormat("FBX", open3d_reader(".fbx")),
}
_SINGLE = tuple(FORMATS)
# trimesh's "tar.bz2" would be taken for a single bzip2 file; "tar" lets tarfile find the compression.
# A .zae is a zip of a Collada file and its textures.
for _suffix, _kind in ((".zae", "zip"), (".zip", "zip"), (".tar.gz", "tar"), (".tgz", "tar"), (".tar.bz2", "tar"),
                       (".tbz2", "tar")):
    FORMATS[_suffix] = MeshFormat(_suffix[1:].upper(), _archive_reader(_kind, _suffix[1:].upper()), archive=True)
READABLE = tuple(FORMATS)
WRITABLE = tuple(k for k, f in FORMATS.items() if f.write is not None)
COMPRESSIONS: dict[str, Callable[[bytes], bytes]] = {".gz": gzip.decompress, ".bz2": bz2.decompress}


def format_of(name: str) -> tuple[str, str | None]:
    """``(format extension, compression extension or None)`` of a file name, both lower case."""
    lower = name.lower()
    archive = next((s for s in FORMATS if s.count(".") > 1 and lower.endswith(s)), None)
    if archive is not None:
        return archive, None
    compression = next((c for c in COMPRESSIONS if lower.endswith(c)), None)
    if compression is not None:
        return PurePosixPath(lower[: -len(compression)]).suffix, compression
    return PurePosixPath(lower).suffix, None


_COLLADA_UP = re.compile(rb"<up_axis>\s*([XYZ])_UP\s*</up_axis>")


def declared_up(suffix: str, data: bytes) -> str:
    """The up axis of a file's ``data``: the one a Collada file declares (``<up_axis>Z_UP</up_axis>``,
    in its header), else its format's convention (:attr:`MeshFormat.up`); +y for an unknown format."""
    if suffix == ".dae":
        found = _COLLADA_UP.search(data[:65536])
        if found:
            return "+" + found.group(1).decode().lower()
    return FORMATS[suffix].up if suffix in FORMATS else "+y"


def file_up(name) -> str:
    """The up axis of the mesh file ``name`` (see :func:`declared_up`); a Collada file's header is read."""
    path = Path(str(name))
    suffix, compression = format_of(path.name)
    data = b""
    if suffix == ".dae" and compression is None and path.is_file():
        with open(path, "rb") as stream:
            data = stream.read(65536)
    return declared_up(suffix, data)


def read_file(data: bytes, suffix: str, compression: str | None, source: str, resolver) -> RawMesh:
    """Decompress ``data`` if needed and read it as a ``suffix`` file."""
    if compression is not None:
        try:
            data = COMPRESSIONS[compression](data)
        except (OSError, EOFError, ValueError, zlib.error) as error:  # what gzip and bz2 raise on bad data
            raise MeshError(f"{source}: not a valid {compression[1:]} file ({error}); check it or decompress it "
                            "first") from None
    return FORMATS[suffix].read(data, source, resolver)
