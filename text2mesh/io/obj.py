"""Wavefront OBJ: vertices (with the common ``v x y z r g b`` colour extension) and polygons."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from text2mesh.errors import MeshError
from text2mesh.io.raw import RawMesh, polygons_from_lists

__all__ = ["read_obj", "write_obj"]


def _line_error(source: str, number: int, line: str, what: str) -> MeshError:
    return MeshError(f"{source}: line {number} is not a valid {what} ({line.strip()[:40]!r}); "
                     "fix the line or re-export the OBJ")


def read_obj(data: bytes, source: str, directory: Path | None = None) -> RawMesh:
    """Parse OBJ bytes. Texture coordinates, normals, groups and materials are ignored.

    Negative face indices are resolved relative to the vertices read so far, as the format says.
    """
    positions: list[list[float]] = []
    colored: list[bool] = []
    polygons: list[list[int]] = []
    # latin-1 never fails to decode; binary junk then shows up as invalid lines or no vertices.
    for number, line in enumerate(data.decode("latin-1").splitlines(), 1):
        if line.startswith("v ") or line.startswith("v\t"):
            parts = line.split()
            try:
                values = [float(t) for t in parts[1:7]]
            except ValueError:
                raise _line_error(source, number, line, "vertex") from None
            if len(values) < 3:
                raise _line_error(source, number, line, "vertex")
            has_color = len(values) == 6
            colored.append(has_color)
            positions.append(values if has_color else values[:3] + [1.0, 1.0, 1.0])
        elif line.startswith("f ") or line.startswith("f\t"):
            count = len(positions)
            try:
                indices = [int(t.partition("/")[0]) for t in line.split()[1:]]
            except ValueError:
                raise _line_error(source, number, line, "face") from None
            resolved = []
            for index in indices:
                if index == 0:
                    raise MeshError(f"{source}: line {number} uses face index 0 (OBJ counts from 1); "
                                    "re-export the OBJ")
                resolved.append(index - 1 if index > 0 else count + index)
            polygons.append(resolved)
    table = np.asarray(positions, dtype=np.float64).reshape(-1, 6)
    notes = []
    colors = None
    if colored and all(colored):
        colors = table[:, 3:6]
        if colors.max(initial=0) > 1.0:  # some exporters write 0..255
            colors = colors / 255.0
            notes.append("vertex colours above 1 read as 0..255")
        colors = np.clip(colors, 0, 1).astype(np.float32)
    elif any(colored):
        notes.append("vertex colours ignored: only some vertices have them")
    sizes, corners = polygons_from_lists(polygons)
    return RawMesh(table[:, :3].copy(), sizes, corners, colors, notes)


def _rows(array: np.ndarray, prefix: str, fmt: str) -> str:
    line = prefix + " " + " ".join([fmt] * array.shape[1]) + "\n"
    return "".join(line % tuple(row) for row in array.tolist())


def write_obj(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None) -> bytes:
    """OBJ bytes: ``v x y z [r g b]`` lines (colours as floats in [0, 1]) and 1-based faces."""
    table = vertices if colors is None else np.concatenate([vertices, colors], 1)
    text = "# written by text2mesh\n" + _rows(table.astype(np.float64), "v", "%.9g") + _rows(faces + 1, "f", "%d")
    return text.encode("ascii")
