"""Selecting a region of a mesh: a part its file names, or a file of face or vertex indices.

Regions are kept as sets of the file's polygons, so they survive the repair's triangulation and
clean-up and every subdivision (each face remembers its polygon in ``Mesh.face_map``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from text2mesh.errors import MeshError
from text2mesh.io.mesh import Mesh

__all__ = ["REST", "part_faces", "part_face_counts", "region_polygons", "faces_of", "assign_regions"]

REST = "rest"
"""The region name of the faces outside every other region."""

_SHOWN_NAMES = 12


def faces_of(mesh: Mesh, polygons: np.ndarray) -> np.ndarray:
    """[F] bool: the faces of ``mesh`` made from the file's ``polygons`` ([K] int64 polygon indices)."""
    if mesh.face_map is None:
        raise MeshError("this mesh does not say which file polygon each face came from; load it with load_mesh")
    return np.isin(mesh.face_map, polygons)


def part_faces(mesh: Mesh, key: str) -> np.ndarray:
    """[F] bool: the faces of the part ``key`` (``"group:legs"``, a key of ``mesh.parts``)."""
    return faces_of(mesh, mesh.parts[key])


def part_face_counts(mesh: Mesh) -> dict[str, int]:
    """Each named part's face count in ``mesh`` (after repair and subdivision), in the file's order."""
    if not mesh.parts:
        return {}
    if mesh.face_map is None:
        raise MeshError("this mesh does not say which file polygon each face came from; load it with load_mesh")
    # faces per file polygon once, then each part's sum: a file of many materials costs one pass
    per_polygon = np.bincount(mesh.face_map, minlength=max(int(mesh.face_map.max()) + 1, mesh.report.file_faces))
    return {key: int(per_polygon[polygons].sum()) for key, polygons in mesh.parts.items()}


def _matching_parts(mesh: Mesh, name: str) -> list[str]:
    if name in mesh.parts:
        return [name]
    return [key for key in mesh.parts if key.partition(":")[2] == name]


def _names_line(mesh: Mesh) -> str:
    keys = list(mesh.parts)
    if not keys:
        return ("the file names no parts (OBJ groups or materials, glTF nodes, PLY labels); select faces "
                "with --region @FILE, a file of face indices")
    shown = ", ".join(keys[:_SHOWN_NAMES]) + (f" and {len(keys) - _SHOWN_NAMES} more" if len(keys) > _SHOWN_NAMES else "")
    return f"its parts are {shown} (see `info MESH`)"


def region_polygons(mesh: Mesh, name: str, source: str = "the mesh") -> np.ndarray:
    """The file polygons ([K] int64, sorted) region ``name`` selects.

    Args:
        mesh: the mesh as loaded (before subdivision, for vertex index files).
        name: a part key (``group:legs``), a bare part name when only one kind has it (``legs``),
            or ``@FILE``: whitespace- or comma-separated 0-based face indices of the file,
            ``#`` comments allowed; a first word ``vertices`` makes them vertex indices (a face
            is selected when all its corners are), ``faces`` says so explicitly.
        source: the mesh file, for messages.

    Raises:
        MeshError: an unknown or ambiguous name (naming the file's parts), an unreadable index
            file or indices out of range, or a region without faces.
    """
    if name.startswith("@"):
        polygons = _indexed_polygons(mesh, Path(name[1:]), source)
    else:
        keys = _matching_parts(mesh, name)
        if not keys:
            raise MeshError(f"--region {name}: {source} has no part of that name; {_names_line(mesh)}")
        distinct = {mesh.parts[key].tobytes() for key in keys}
        if len(distinct) > 1:
            raise MeshError(f"--region {name}: {source} has {len(keys)} parts of that name ({', '.join(keys)}) "
                            f"with different faces; give one of them in full")
        polygons = mesh.parts[keys[0]]
    if not faces_of(mesh, polygons).any():
        raise MeshError(f"--region {name}: none of its faces is left in {source} after repair (degenerate or "
                        "duplicate faces); select other faces")
    return np.unique(polygons).astype(np.int64)


def _indexed_polygons(mesh: Mesh, path: Path, source: str) -> np.ndarray:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as error:
        raise MeshError(f"--region @{path}: cannot be read ({error.strerror}); check the path") from None
    words = " ".join(line.partition("#")[0] for line in text.splitlines()).replace(",", " ").split()
    kind = "faces"
    if words and words[0].lower() in ("faces", "vertices"):
        kind, words = words[0].lower(), words[1:]
    try:
        indices = np.array(words, dtype=np.int64)
    except (ValueError, OverflowError):
        bad = next((w for w in words if not w.lstrip("-").isdigit()), None)
        what = f"{bad!r} is not an index" if bad is not None else "an index is too large"
        raise MeshError(f"--region @{path}: {what}; list 0-based {kind} indices") from None
    if not len(indices):
        raise MeshError(f"--region @{path}: the file lists no indices; list 0-based {kind} indices")
    count = mesh.report.file_faces if kind == "faces" else mesh.report.file_vertices
    outside = indices[(indices < 0) | (indices >= count)]
    if len(outside):
        raise MeshError(f"--region @{path}: index {int(outside[0])} is outside the {count} {kind} of {source} "
                        "(indices count from 0)")
    if kind == "faces":
        return indices
    if mesh.face_map is None:
        raise MeshError("this mesh does not say which file polygon each face came from; load it with load_mesh")
    chosen = np.zeros(count, dtype=bool)
    chosen[indices] = True
    corners = mesh.vertex_map[mesh.faces]  # file vertex of each corner (-1: made by subdivision)
    inside = ((corners >= 0) & chosen[np.maximum(corners, 0)]).all(axis=1)
    # a polygon is selected when all its triangles are
    polygons, outside_triangles = mesh.face_map[inside], mesh.face_map[~inside]
    return np.setdiff1d(polygons, outside_triangles)


def assign_regions(mesh: Mesh, names: list[str], source: str = "the mesh", *,
                   loaded: Mesh | None = None) -> tuple[np.ndarray, list[str]]:
    """Each face's region: ``(region [F] int64, -1 outside every region; notes)``.

    A face in several regions goes to the last of them (the later ``--region``); each such overlap
    is one line of ``notes``. ``loaded`` is the mesh as read, before ``mesh`` was subdivided: the
    regions are selected there (vertex index files name its vertices), then found in ``mesh``.

    Raises:
        MeshError: a region that cannot be selected, or one left without faces by the later ones.
    """
    region = np.full(len(mesh.faces), -1, dtype=np.int64)
    notes = []
    for index, name in enumerate(names):
        selected = faces_of(mesh, region_polygons(mesh if loaded is None else loaded, name, source))
        for earlier in np.unique(region[selected & (region >= 0)]):
            shared = int((selected & (region == earlier)).sum())
            notes.append(f"--region {names[earlier]} and --region {name} share {shared} faces: they take {name}'s "
                         "prompt (the later region wins)")
        region[selected] = index
    for index, name in enumerate(names):
        if not (region == index).any():
            raise MeshError(f"--region {name}: every one of its faces is in a later region; drop it or select "
                            "other faces")
    return region, notes
