"""The mesh formats: one entry per file extension, each with its reader and (maybe) writer.

An archive (.zip, .tar.gz, .tgz, .tar.bz2) is read member by member, each by its own extension,
and the meshes are merged; a single compressed file (``mesh.obj.bz2``, ``mesh.ply.gz``) is read
as what its inner extension says. Either way the up axis is the inner format's.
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

__all__ = ["MeshFormat", "FORMATS", "READABLE", "WRITABLE", "COMPRESSIONS", "format_of", "read_file", "decompressed",
           "file_up", "file_up_and_how", "declared_up", "up_of", "MESHES_DISAGREE"]


@dataclass(frozen=True)
class MeshFormat:
    """A file format.

    Attributes:
        name: what messages call it.
        read: ``(data: bytes, source: str, resolver) -> RawMesh``; ``resolver`` finds the files
            a file refers to (a trimesh resolver, or None for a stream).
        write: ``(vertices [V, 3] float, faces [F, 3] int64, colors [V, 3] float or None,
            normals [V, 3] float32, material=None) -> bytes``, or None when the format is
            read-only; ``material`` is ``{"roughness": [V], "metallic": [V]}`` float or None
            (what the format keeps of it is the writer's: OBJ has no place for it).
        archive: the file holds other mesh files.
        up: the axis the format calls up by convention or by its specification (glTF: +y by
            its specification, 3MF: +z by its specification, STL: +z by the convention of the
            3D printing tools that write it; Collada files declare theirs, see :func:`declared_up`).
    """

    name: str
    read: Callable[..., RawMesh]
    write: Callable[..., bytes] | None = None
    archive: bool = False
    up: str = "+y"


def _without_normals(write, material: bool = True):
    """``write(vertices, faces, colors[, material])`` as a :attr:`MeshFormat.write`; ``material`` False drops it."""
    if not material:
        return lambda vertices, faces, colors, normals, material=None: write(vertices, faces, colors)
    return lambda vertices, faces, colors, normals, material=None: write(vertices, faces, colors, material)


def _archive_members(data: bytes, kind: str, name: str, source: str) -> tuple[dict, list[tuple[str, str]]]:
    """``(every member {name: stream}, the mesh members [(name, format extension)])`` of an archive."""
    try:
        members = decompress(io.BytesIO(data), kind)
    except Exception as error:  # zipfile, tarfile and the decompressors each raise their own
        raise damaged(source, name, error) from None
    meshes = []
    for member in members:
        suffix, compression = format_of(member)
        # Textures, materials and buffers are read through the resolver; macOS adds "._" copies.
        if compression or suffix not in FORMATS or FORMATS[suffix].archive or PurePosixPath(member).name.startswith("._"):
            continue
        meshes.append((member, suffix))
    return members, meshes


def _archive_reader(kind: str, name: str):
    def read(data: bytes, source: str, resolver=None) -> RawMesh:
        members, meshes = _archive_members(data, kind, name, source)
        parts, sources = [], []
        for member, suffix in meshes:
            folder = str(PurePosixPath(member).parent)
            inner = ZipResolver(members).namespaced(folder) if folder != "." else ZipResolver(members)
            stream = members[member]
            stream.seek(0)
            sources.append(f"{source}:{member}")
            parts.append(FORMATS[suffix].read(stream.read(), sources[-1], inner))
        if not parts:
            raise MeshError(f"{source}: the archive holds no mesh file ({', '.join(_SINGLE)}); check what it contains")
        return concatenate(parts, sources)

    return read


FORMATS: dict[str, MeshFormat] = {
    ".obj": MeshFormat("OBJ", read_obj, _without_normals(write_obj, material=False)),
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
_ARCHIVES = {".zae": "zip", ".zip": "zip", ".tar.gz": "tar", ".tgz": "tar", ".tar.bz2": "tar", ".tbz2": "tar"}
for _suffix, _kind in _ARCHIVES.items():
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
_HEADER = 65536
"""Bytes of a file searched for a declared up axis (a Collada header)."""
MESHES_DISAGREE = "its meshes disagree"
"""What :func:`up_of` says of an archive whose meshes' formats call different axes up."""


def up_of(suffix: str, data: bytes, source: str = "") -> tuple[str, str]:
    """``(up axis, how it was chosen)`` of a file's (uncompressed) ``data``, ``suffix`` its format.

    A Collada file's own ``<up_axis>`` (in its header), else its format's convention
    (:attr:`MeshFormat.up`); +y for an unknown format. An archive takes its meshes' axis, each by
    its own format (a zipped STL is Z-up, as the STL is); when they disagree, +y.
    """
    if suffix not in FORMATS:
        return "+y", "the default for an unknown format"
    if FORMATS[suffix].archive:
        return _archive_up(suffix, data, source)
    if suffix == ".dae":
        found = _COLLADA_UP.search(data[:_HEADER])
        if found:
            return "+" + found.group(1).decode().lower(), "as the file declares"
    return FORMATS[suffix].up, f"by the {suffix[1:].upper()} convention"


def _archive_up(suffix: str, data: bytes, source: str) -> tuple[str, str]:
    """:func:`up_of` an archive: the axis its mesh members agree on."""
    try:
        members, meshes = _archive_members(data, _ARCHIVES[suffix], FORMATS[suffix].name, source)
    except MeshError:  # reading it says what is wrong with it
        return "+y", "the default"
    chosen = {}
    for member, member_suffix in meshes:
        members[member].seek(0)
        chosen[member] = up_of(member_suffix, members[member].read(_HEADER))
    axes = {up for up, _ in chosen.values()}
    if len(chosen) == 1:
        member, (up, how) = next(iter(chosen.items()))
        return up, f"as its mesh {member} declares" if how == "as the file declares" else f"{how} of its mesh {member}"
    if len(axes) == 1:
        return axes.pop(), f"by the formats of its {len(chosen)} meshes, which agree"
    if not axes:
        return "+y", "the default"
    listing = ", ".join(f"{PurePosixPath(member).name} {up}" for member, (up, _) in chosen.items())
    return "+y", f"the default: {MESHES_DISAGREE} ({listing}), pass --up to choose"


def declared_up(suffix: str, data: bytes) -> str:
    """The up axis of a file's (uncompressed) ``data``: see :func:`up_of`."""
    return up_of(suffix, data)[0]


def file_up_and_how(name) -> tuple[str, str]:
    """``(up axis, how it was chosen)`` of the mesh file ``name`` (see :func:`up_of`); a Collada
    file's header or an archive's members are read (a missing file: its format's convention)."""
    path = Path(str(name))
    suffix, compression = format_of(path.name)
    data = b""
    if (suffix == ".dae" or (suffix in FORMATS and FORMATS[suffix].archive)) and path.is_file():
        opener = {None: open, ".gz": gzip.open, ".bz2": bz2.open}[compression]
        try:
            with opener(path, "rb") as stream:
                data = stream.read(_HEADER if suffix == ".dae" else -1)
        except (OSError, EOFError, ValueError, zlib.error):  # a damaged file: reading it says so
            data = b""
    return up_of(suffix, data, str(path))


def file_up(name) -> str:
    """The up axis of the mesh file ``name``: see :func:`file_up_and_how`."""
    return file_up_and_how(name)[0]


def decompressed(data: bytes, compression: str | None, source: str) -> bytes:
    """``data`` decompressed as ``compression`` (``".gz"``, ``".bz2"`` or None: as it is)."""
    if compression is None:
        return data
    try:
        return COMPRESSIONS[compression](data)
    except (OSError, EOFError, ValueError, zlib.error) as error:  # what gzip and bz2 raise on bad data
        raise MeshError(f"{source}: not a valid {compression[1:]} file ({error}); check it or decompress it "
                        "first") from None


def read_file(data: bytes, suffix: str, compression: str | None, source: str, resolver) -> RawMesh:
    """Decompress ``data`` if needed and read it as a ``suffix`` file."""
    return FORMATS[suffix].read(decompressed(data, compression, source), source, resolver)
