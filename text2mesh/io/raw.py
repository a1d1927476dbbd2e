"""What a format reader hands over: the file's vertices and polygons exactly as stored."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["RawMesh", "polygons_from_rows", "polygons_from_lists"]


@dataclass
class RawMesh:
    """A mesh as read from a file, before any repair.

    Attributes:
        vertices: [N, 3] float64, the file's vertex list in file order.
        face_sizes: [F] int64, the number of corners of each polygon (may be < 3 for bad faces).
        corners: [sum(face_sizes)] int64, the polygons' vertex indices, concatenated (0-based,
            not yet range-checked).
        colors: [N, 3] float32 in [0, 1] or None when the file has no vertex colours.
        notes: one line per format-specific remark the repair report should show.
        texture_coordinates: the file has texture coordinates (which are not read).
    """

    vertices: np.ndarray
    face_sizes: np.ndarray
    corners: np.ndarray
    colors: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)
    texture_coordinates: bool = False


def polygons_from_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(face_sizes, corners)`` of polygons that all have the same corner count.

    Args:
        rows: [F, K] integer array, one polygon per row.
    """
    rows = np.asarray(rows, dtype=np.int64)
    if rows.ndim != 2:
        rows = rows.reshape(len(rows), -1)
    return np.full(len(rows), rows.shape[1], dtype=np.int64), rows.reshape(-1)


def polygons_from_lists(polygons: list) -> tuple[np.ndarray, np.ndarray]:
    """``(face_sizes, corners)`` of polygons given as a list of index sequences."""
    sizes = np.fromiter((len(p) for p in polygons), dtype=np.int64, count=len(polygons))
    if len(polygons) == 0:
        return sizes, np.zeros(0, dtype=np.int64)
    corners = np.fromiter((i for p in polygons for i in p), dtype=np.int64, count=int(sizes.sum()))
    return sizes, corners
