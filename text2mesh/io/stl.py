"""STL, ascii and binary: a list of triangles with their own corners."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from text2mesh.errors import MeshError
from text2mesh.io.raw import RawMesh, polygons_from_rows

__all__ = ["read_stl", "merge_identical_positions"]

_VERTEX = re.compile(rb"vertex\s+(\S+)\s+(\S+)\s+(\S+)")
_BINARY_TRIANGLE = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])


def _corners(data: bytes, source: str) -> np.ndarray:
    if len(data) >= 84:
        count = int(np.frombuffer(data, "<u4", 1, 80)[0])
        if 84 + count * _BINARY_TRIANGLE.itemsize == len(data):
            table = np.frombuffer(data, _BINARY_TRIANGLE, count, 84)
            return table["corners"].reshape(-1, 3).astype(np.float64)
    if data.lstrip()[:5].lower() == b"solid":
        matches = _VERTEX.findall(data)
        try:
            corners = np.array(matches, dtype=np.float64).reshape(-1, 3)
        except ValueError:
            raise MeshError(f"{source}: an ascii STL vertex is not numeric; re-export the file") from None
        if len(corners) % 3:
            raise MeshError(f"{source}: ascii STL has {len(corners)} vertices, not a multiple of 3; "
                            "the file is truncated, re-export it")
        return corners
    raise MeshError(f"{source}: neither a binary STL (size does not match its triangle count) nor an ascii "
                    "STL (no 'solid' header); check the file or re-export it")


def read_stl(data: bytes, source: str, directory: Path | None = None) -> RawMesh:
    """Parse STL bytes.

    STL stores every triangle's corners separately, with no shared vertices: corners at exactly the
    same position are merged (in order of first appearance) so that the surface is connected. This
    is the only format where vertices are merged, and the report says how many.
    """
    corners = _corners(data, source)
    if len(corners) == 0:
        return RawMesh(corners, np.zeros(0, np.int64), np.zeros(0, np.int64))
    vertices, triangles = merge_identical_positions(corners, np.arange(len(corners)).reshape(-1, 3))
    sizes, flat = polygons_from_rows(triangles)
    note = (f"STL has no shared vertices: merged {len(corners)} triangle corners at identical positions "
            f"into {len(vertices)} vertices")
    return RawMesh(vertices, sizes, flat, None, [note])


def merge_identical_positions(points: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge points at exactly the same position, numbered in order of first appearance.

    Args:
        points: [N, 3] float64.
        faces: [F, 3] int64 into ``points``.

    Returns:
        ``(unique points [M, 3], faces [F, 3] into them)``.
    """
    unique, first, inverse = np.unique(points, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return unique[order], rank[inverse.reshape(-1)][faces]
