"""Loading meshes from files or streams and saving them atomically."""

from __future__ import annotations

import contextlib
import json
import os
import struct
import tempfile
from pathlib import Path

import numpy as np
from trimesh.resolvers import FilePathResolver

from text2mesh.errors import MeshError
from text2mesh.io.colors import colors_as_float
from text2mesh.io.formats import (COMPRESSIONS, FORMATS, MESHES_DISAGREE, READABLE, WRITABLE, decompressed, format_of,
                                  up_of)
from text2mesh.io.mesh import DEFAULT_MAX_FACES, Mesh, _normals_and_fallbacks, as_numpy, build_mesh
from text2mesh.io.ply import read_vertex_properties

__all__ = ["atomic_write", "write_if_changed", "load_mesh", "save_mesh", "load_vertex_material", "write_probe_error"]

def write_probe_error(folder) -> OSError | None:
    """Why a file cannot be created in ``folder`` (a real probe file, removed at once), or None.

    Permission bits say nothing about root, read-only mounts or /proc, so only a write tells.
    """
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as error:
        return error
    return None


# Malformed files surface as these inside the parsers; they become one-line MeshErrors.
_PARSE_ERRORS = (ValueError, IndexError, KeyError, TypeError, OverflowError, struct.error, json.JSONDecodeError,
                 UnicodeError, MemoryError)


def _suffix(file_type: str | None, name: str, source: str) -> tuple[str, str | None]:
    """``(format extension, compression extension or None)`` from ``file_type`` or the file name."""
    if file_type is not None:
        name = "file" + ("" if file_type.startswith(".") else ".") + file_type
    suffix, compression = format_of(Path(name).name)
    if suffix not in FORMATS or (compression and FORMATS[suffix].archive):
        shown = f"'{suffix}'" if suffix else "no extension"
        raise MeshError(f"{source}: unknown mesh format ({shown}); convert it to one of {', '.join(READABLE)} "
                        f"(optionally compressed: {', '.join(COMPRESSIONS)}), for example by exporting it from "
                        "Blender or MeshLab")
    return suffix, compression


def load_mesh(path_or_file, file_type: str | None = None, *, max_faces: int = DEFAULT_MAX_FACES,
              frame: str | None = "box", up: str | None = "+y") -> Mesh:
    """Read, repair and normalize a triangle mesh.

    Args:
        path_or_file: a path (str or PathLike) or a binary file object.
        file_type: the format as an extension (``"obj"``, ``".ply"``, ...); by default taken from
            the file name.
        max_faces: the largest number of triangles accepted (after triangulation).
        frame: the frame to normalize the mesh into, "box" (the unit bounding box) or "sphere"
            (the stylize frame, see :data:`~text2mesh.io.mesh.FRAMES`); None keeps the file's
            coordinates. The transform is kept in ``mesh.normalization``.
        up: the file's up axis (``"+x"``, ``"-z"``, ... or ``"y"``, ``"z"``), turned onto +y
            before the frame is fitted; None: the file's own (a Collada ``<up_axis>``) or its
            format's convention (+z for STL and 3MF, +y otherwise; an archive's meshes by their
            own formats; see :func:`~text2mesh.io.formats.up_of`).

    Returns:
        The repaired :class:`Mesh`; ``mesh.report`` counts every repair step.

    Raises:
        MeshError: one line naming the file and the fix, for any file that cannot be used.
    """
    resolver = None  # finds the files a mesh refers to (glTF buffers, archive members)
    if isinstance(path_or_file, (str, os.PathLike)):
        path = Path(path_or_file)
        source = str(path)
        if path.is_dir():
            raise MeshError(f"{source} is a directory; pass a mesh file ({', '.join(READABLE)})")
        if not path.exists():
            raise MeshError(f"{source}: no such file; check the path")
        suffix, compression = _suffix(file_type, path.name, source)
        try:
            data = path.read_bytes()
        except OSError as error:
            raise MeshError(f"{source}: cannot be read ({error.strerror}); check its permissions") from None
        resolver = FilePathResolver(str(path.absolute()))
    elif hasattr(path_or_file, "read"):
        name = str(getattr(path_or_file, "name", "") or "")
        source = name or "<stream>"
        suffix, compression = _suffix(file_type, name, source)
        data = path_or_file.read()
        if isinstance(data, str):
            data = data.encode("utf-8")
    else:
        raise MeshError(f"expected a path or a binary file object, got {type(path_or_file).__name__}")
    if not data.strip():
        raise MeshError(f"{source} is empty; pass a mesh file with vertices and faces")
    fmt = FORMATS[suffix]
    data = decompressed(data, compression, source)
    try:
        raw = fmt.read(data, source, resolver)
    except MeshError:
        raise
    except _PARSE_ERRORS as error:
        raise MeshError(f"{source}: not a readable {fmt.name} file ({type(error).__name__}: "
                        f"{str(error)[:60]}); check the file or re-export it") from None
    if up is None:
        up, how = up_of(suffix, data, source)
        if MESHES_DISAGREE in how:  # an archive of Z-up and Y-up meshes: say which axis was taken
            raw.notes.append(f"up axis {up}, {how}")
    return build_mesh(raw, source, max_faces=max_faces, frame=frame, up=up)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb"):
    """Open a temporary file beside ``path``; on success it replaces ``path``, on error it vanishes.

    Readers never see a half-written file, and an interrupted write leaves the old one in place.
    Missing parent directories are created.

    Args:
        path: the file to write.
        mode: ``"wb"`` or ``"w"``.

    Yields:
        The open temporary file.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(handle, mode) as stream:
            yield stream
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(temporary, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        os.replace(temporary, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


def write_if_changed(path: str | os.PathLike, data: bytes) -> bool:
    """Write ``data`` atomically unless ``path`` already holds exactly it; returns whether it wrote.

    A rerun that computes the same summary leaves the file, and its modification time, alone.
    """
    target = Path(path)
    if target.is_file() and target.read_bytes() == data:
        return False
    with atomic_write(target) as stream:
        stream.write(data)
    return True


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _material(roughness, metallic, count: int, target: Path) -> dict[str, np.ndarray] | None:
    """``{"roughness": [V], "metallic": [V]}`` float32 in [0, 1] checked against ``count`` vertices, or None."""
    if roughness is None and metallic is None:
        return None
    if roughness is None or metallic is None:
        raise MeshError(f"{target}: roughness and metallic go together; pass both [V] arrays or neither")
    material = {}
    for name, values in (("roughness", roughness), ("metallic", metallic)):
        array = as_numpy(values, name).astype(np.float64)
        if array.shape != (count,):
            raise MeshError(f"{target}: {name} must have shape [{count}] (one value per vertex), "
                            f"got {list(array.shape)}")
        if not np.isfinite(array).all() or array.min(initial=0) < 0 or array.max(initial=0) > 1:
            raise MeshError(f"{target}: {name} must be finite values in [0, 1]; nothing was written")
        material[name] = array.astype(np.float32)
    return material


def save_mesh(mesh: Mesh, path, colors=None, *, roughness=None, metallic=None, normalized: bool = False) -> None:
    """Write a mesh as PLY (binary), OBJ or GLB, chosen by the extension; atomically.

    Args:
        mesh: the mesh; ``mesh.vertices`` may be replaced (``dataclasses.replace``) by displaced
            vertices, [V, 3] float (numpy or tensor).
        path: the output file; missing parent directories are created.
        colors: [V, 3] float in [0, 1] or uint8 vertex colours (numpy or tensor); by default
            ``mesh.colors`` (which may be None: no colours written).
        roughness, metallic: [V] float in [0, 1] (numpy or tensor), both or neither: the
            material of ``--material pbr``. PLY keeps them as float vertex properties
            ``roughness`` and ``metallic``; GLB as its material's factors (their means); OBJ
            not at all (it keeps vertex colours only). None: no material, the files as before.
        normalized: write the normalized vertices as they are instead of mapping them back to
            the input file's frame.

    Raises:
        MeshError: unknown extension, shapes that do not match, NaN vertices, a material given
            half or out of [0, 1], or a failed write.
            Nothing is written then.
    """
    if not isinstance(mesh, Mesh):
        raise MeshError(f"save_mesh needs a Mesh, got {type(mesh).__name__}; build one with load_mesh or mesh_from_arrays")
    target = Path(path)
    suffix = target.suffix.lower()
    if suffix not in WRITABLE:
        raise MeshError(f"{target}: cannot write '{suffix}' files; use one of {', '.join(WRITABLE)}")
    if target.is_dir():
        raise MeshError(f"{target} is a directory; pass an output file name ending in {', '.join(WRITABLE)}")
    vertices = as_numpy(mesh.vertices, "mesh.vertices").astype(np.float64)
    faces = as_numpy(mesh.faces, "mesh.faces").astype(np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise MeshError(f"{target}: mesh.vertices must have shape [V, 3], got {list(vertices.shape)}")
    if faces.ndim != 2 or faces.shape[1] != 3 or (len(faces) and (faces.min() < 0 or faces.max() >= len(vertices))):
        raise MeshError(f"{target}: mesh.faces must be [F, 3] indices into the {len(vertices)} vertices")
    if not np.isfinite(vertices).all():
        raise MeshError(f"{target}: the vertices contain NaN or infinite values; nothing was written")
    chosen = mesh.colors if colors is None else colors
    color_array = None if chosen is None else colors_as_float(chosen, len(vertices))
    material = _material(roughness, metallic, len(vertices), target)
    if not normalized:
        vertices = mesh.normalization.to_original(vertices)
    weld = mesh.weld if mesh.weld is not None and len(mesh.weld) == len(vertices) else None
    normals, _ = _normals_and_fallbacks(vertices, faces, weld)
    # without a material, the writers are called exactly as before it existed (the same bytes)
    write = FORMATS[suffix].write
    data = write(vertices, faces, color_array, normals) if material is None else write(
        vertices, faces, color_array, normals, material)
    try:
        with atomic_write(target) as stream:
            stream.write(data)
    except OSError as error:
        raise MeshError(f"{target}: cannot be written ({error.strerror}); check the directory and its permissions") from None


def load_vertex_material(path, mesh: Mesh) -> tuple[np.ndarray, np.ndarray] | None:
    """The per-vertex material a ``--material pbr`` run wrote into the PLY file ``path``, for ``mesh``
    loaded from that file: ``(roughness [V], metallic [V])`` float32, or None when the file has none
    (a diffuse run, or a format without per-vertex material).

    The values are read by the file's own vertex index (``mesh.vertex_map``), so the repair's
    reordering and dropped vertices are followed.

    Raises:
        MeshError: the file is unreadable, or has one of the two properties without the other.
    """
    source = Path(path)
    if source.suffix.lower() != ".ply":
        return None
    try:
        data = source.read_bytes()
    except OSError as error:
        raise MeshError(f"{source}: cannot be read ({error.strerror})") from None
    found = read_vertex_properties(data, str(source), ("roughness", "metallic"))
    if not found:
        return None
    if len(found) != 2:
        raise MeshError(f"{source}: has {', '.join(found)} but not both roughness and metallic; write both")
    index = np.asarray(mesh.vertex_map, dtype=np.int64)
    if index.min(initial=0) < 0 or index.max(initial=-1) >= len(found["roughness"]):
        raise MeshError(f"{source}: its material does not cover the mesh's vertices (was the mesh subdivided?)")
    return tuple(np.clip(found[name][index], 0, 1).astype(np.float32) for name in ("roughness", "metallic"))
