"""Wavefront OBJ: vertices (with the common ``v x y z r g b`` colour extension) and polygons.

Read here rather than by trimesh, whose OBJ reader splits vertices by their texture coordinates
and normals, copies the vertex list per material, resolves relative indices from the end of the
file and misreads face lines that mix ``v/vt/vn`` and bare indices: the style field needs the
file's vertex list and polygons exactly.
"""

from __future__ import annotations

import numpy as np

from text2mesh.errors import MeshError
from text2mesh.io.raw import RawMesh

__all__ = ["read_obj"]


def _line_error(source: str, number: int, line: str, what: str) -> MeshError:
    return MeshError(f"{source}: line {number} is not a valid {what} ({line.strip()[:40]!r}); "
                     "fix the line or re-export the OBJ")


def _fields(lines: list[str], at: np.ndarray, dtype, source: str, what: str, keep: int | None = None):
    """``(counts [N], values)``: the numbers after the keyword of each line, the first of each ``a/b/c``."""
    parts = [lines[i].split()[1:keep] for i in at]
    try:
        values = np.array([t.partition("/")[0] for p in parts for t in p], dtype=dtype)
    except ValueError:
        for index, p in zip(at, parts):
            try:
                np.array([t.partition("/")[0] for t in p], dtype=dtype)
            except ValueError:
                raise _line_error(source, int(index) + 1, lines[index], what) from None
        raise
    return np.array([len(p) for p in parts], dtype=np.int64), values


def read_obj(data: bytes, source: str, resolver=None) -> RawMesh:
    """Parse OBJ bytes. Texture coordinates and normals are ignored; the faces under each group
    (``g``), object (``o``) and material (``usemtl``) line become the parts ``group:NAME``,
    ``object:NAME`` and ``material:NAME``.

    Negative face indices are resolved relative to the vertices read so far, as the format says.
    """
    # latin-1 never fails to decode; binary junk then shows up as invalid lines or no vertices.
    lines = data.decode("latin-1").splitlines()
    vertex_at = np.array([i for i, line in enumerate(lines) if line.startswith(("v ", "v\t"))], dtype=np.int64)
    face_at = np.array([i for i, line in enumerate(lines) if line.startswith(("f ", "f\t"))], dtype=np.int64)
    widths, values = _fields(lines, vertex_at, np.float64, source, "vertex", keep=7)
    if (widths < 3).any():
        bad = int(vertex_at[np.flatnonzero(widths < 3)[0]])
        raise _line_error(source, bad + 1, lines[bad], "vertex")
    starts = (np.cumsum(widths) - widths)[:, None]
    vertices = values[starts + np.arange(3)].reshape(-1, 3)
    sizes, corners = _fields(lines, face_at, np.int64, source, "face")
    if (corners == 0).any():
        face = int(np.searchsorted(np.cumsum(sizes), np.flatnonzero(corners == 0)[0], side="right"))
        raise MeshError(f"{source}: line {face_at[face] + 1} uses face index 0 (OBJ counts from 1); re-export the OBJ")
    seen = np.repeat(np.searchsorted(vertex_at, face_at), sizes)  # vertices defined before each face
    corners = np.where(corners < 0, seen + corners, corners - 1)
    notes, colors = [], None
    if len(widths) and (widths >= 6).all():
        colors = values[starts + np.arange(3, 6)]
        if colors.max(initial=0) > 1.0:  # some exporters write 0..255
            colors = colors / 255.0
            notes.append("vertex colours above 1 read as 0..255")
        colors = np.clip(colors, 0, 1).astype(np.float32)
    elif (widths >= 6).any():
        notes.append("vertex colours ignored: only some vertices have them")
    uvs = any(line.startswith(("vt ", "vt\t")) for line in lines)
    return RawMesh(vertices, sizes, corners, colors, notes, texture_coordinates=uvs, parts=_named_parts(lines, face_at))


_PART_KEYWORDS = (("g", "group"), ("o", "object"), ("usemtl", "material"))


def _named_parts(lines: list[str], face_at: np.ndarray) -> dict[str, np.ndarray]:
    """The faces under each ``g``, ``o`` and ``usemtl`` line (a ``g`` line may name several groups)."""
    # one pass over the lines that can start a keyword (a vertex or face line never does)
    found: dict[str, list[int]] = {keyword: [] for keyword, _ in _PART_KEYWORDS}
    for i, line in enumerate(lines):
        if line[:1] in ("g", "o", "u"):
            keyword = line.split(maxsplit=1)[0]
            if keyword in found:
                found[keyword].append(i)
    parts: dict[str, list[np.ndarray]] = {}
    for keyword, kind in _PART_KEYWORDS:
        at = found[keyword]
        if not at:
            continue
        names = [lines[i].split()[1:] for i in at]
        if kind != "group":  # only groups list several names; an object or material name may hold spaces
            names = [[" ".join(n)] if n else [] for n in names]
        latest = np.searchsorted(np.asarray(at), face_at) - 1  # the last such line before each face
        order = np.argsort(latest, kind="stable")
        lines_used, starts = np.unique(latest[order], return_index=True)
        for line, faces in zip(lines_used, np.split(order, starts[1:])):
            for name in names[line] if line >= 0 else ():
                parts.setdefault(f"{kind}:{name}", []).append(faces)
    return {name: np.sort(np.concatenate(faces)).astype(np.int64) for name, faces in parts.items()}
