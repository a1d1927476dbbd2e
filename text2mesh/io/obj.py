"""Wavefront OBJ: vertices (with the common ``v x y z r g b`` colour extension) and polygons."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from text2mesh.errors import MeshError
from text2mesh.io.raw import RawMesh

__all__ = ["read_obj", "write_obj"]


def _line_error(source: str, number: int, line: str, what: str) -> MeshError:
    return MeshError(f"{source}: line {number} is not a valid {what} ({line.strip()[:40]!r}); "
                     "fix the line or re-export the OBJ")


def _vertex_table(lines: list[str], numbers: np.ndarray, source: str) -> tuple[np.ndarray, bool, bool]:
    """[N, 6] positions + colours of ``v`` lines; whether all have colours, whether some do."""
    parts = [line.split()[1:7] for line in lines]
    lengths = np.fromiter(map(len, parts), dtype=np.int64, count=len(parts))
    bad = np.flatnonzero(lengths < 3)
    if len(bad):
        raise _line_error(source, int(numbers[bad[0]]), lines[bad[0]], "vertex")
    colored = lengths == 6
    if colored.all() or not colored.any():
        width = 6 if colored.all() else 3
        parts = [p[:width] for p in parts] if (lengths != width).any() else parts
        try:
            table = np.array(parts, dtype=np.float64).reshape(-1, width)
        except ValueError:
            table = None
        if table is not None:
            if width == 3:
                table = np.concatenate([table, np.ones_like(table)], 1)
            return table, bool(colored.all()) and len(parts) > 0, bool(colored.any())
    rows = []
    for line, number, p in zip(lines, numbers, parts):
        try:
            values = [float(t) for t in p]
        except ValueError:
            raise _line_error(source, int(number), line, "vertex") from None
        rows.append(values if len(values) == 6 else values[:3] + [1.0, 1.0, 1.0])
    return np.asarray(rows, dtype=np.float64).reshape(-1, 6), bool(colored.all()), bool(colored.any())


def _face_corners(lines: list[str], numbers: np.ndarray, source: str) -> tuple[np.ndarray, np.ndarray]:
    """``(face_sizes, corners)`` of ``f`` lines, indices as written (1-based or negative)."""
    parts = [line.split()[1:] for line in lines]
    sizes = np.fromiter(map(len, parts), dtype=np.int64, count=len(parts))
    tokens = [t for p in parts for t in p]
    if any("/" in t for t in tokens):
        tokens = [t.partition("/")[0] for t in tokens]
    try:
        corners = np.array(tokens, dtype=np.int64) if tokens else np.zeros(0, np.int64)
    except ValueError:
        for line, number, p in zip(lines, numbers, parts):
            try:
                [int(t.partition("/")[0]) for t in p]
            except ValueError:
                raise _line_error(source, int(number), line, "face") from None
        raise
    return sizes, corners


def read_obj(data: bytes, source: str, directory: Path | None = None) -> RawMesh:
    """Parse OBJ bytes. Texture coordinates, normals, groups and materials are ignored.

    Negative face indices are resolved relative to the vertices read so far, as the format says.
    """
    # latin-1 never fails to decode; binary junk then shows up as invalid lines or no vertices.
    lines = data.decode("latin-1").splitlines()
    vertex_numbers = np.array([i for i, line in enumerate(lines) if line.startswith(("v ", "v\t"))], dtype=np.int64)
    face_numbers = np.array([i for i, line in enumerate(lines) if line.startswith(("f ", "f\t"))], dtype=np.int64)
    table, all_colored, some_colored = _vertex_table([lines[i] for i in vertex_numbers], vertex_numbers + 1, source)
    sizes, corners = _face_corners([lines[i] for i in face_numbers], face_numbers + 1, source)
    if (corners == 0).any():
        face = int(np.searchsorted(np.cumsum(sizes), np.flatnonzero(corners == 0)[0], side="right"))
        raise MeshError(f"{source}: line {face_numbers[face] + 1} uses face index 0 (OBJ counts from 1); "
                        "re-export the OBJ")
    negative = corners < 0
    if negative.any():  # relative to the number of vertices defined before the face's line
        seen = np.searchsorted(vertex_numbers, face_numbers)
        corners = np.where(negative, np.repeat(seen, sizes) + corners, corners - 1)
    else:
        corners = corners - 1
    notes = []
    colors = None
    if all_colored:
        colors = table[:, 3:6]
        if colors.max(initial=0) > 1.0:  # some exporters write 0..255
            colors = colors / 255.0
            notes.append("vertex colours above 1 read as 0..255")
        colors = np.clip(colors, 0, 1).astype(np.float32)
    elif some_colored:
        notes.append("vertex colours ignored: only some vertices have them")
    has_uvs = any(line.startswith(("vt ", "vt\t")) for line in lines)
    return RawMesh(table[:, :3].copy(), sizes, corners, colors, notes, texture_coordinates=has_uvs)


def _rows(array: np.ndarray, prefix: str, fmt: str) -> str:
    line = prefix + " " + " ".join([fmt] * array.shape[1]) + "\n"
    return "".join(line % tuple(row) for row in array.tolist())


def write_obj(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None) -> bytes:
    """OBJ bytes: ``v x y z [r g b]`` lines (colours as floats in [0, 1]) and 1-based faces."""
    table = vertices if colors is None else np.concatenate([vertices, colors], 1)
    text = "# written by text2mesh\n" + _rows(table.astype(np.float64), "v", "%.9g") + _rows(faces + 1, "f", "%d")
    return text.encode("ascii")
