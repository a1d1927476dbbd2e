"""Welding for shading: vertices at the same position share one normal, and so one displacement.

Exporters split vertices along UV and normal seams (glTF, FBX, most OBJ exports): the copies sit
at the same position but belong to different faces. Each copy's own normal would push it in its
own direction and tear the seam open. The weld map keeps every copy in the file's vertex list
and order (nothing is merged) and names the group it shades with.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

__all__ = ["WELD_TOLERANCE", "weld_map", "welded_counts"]

WELD_TOLERANCE = 1e-6
"""Vertices closer than this fraction of the bounding radius (about the vertex mean) are one point.
Far below any edge a mesh under two million faces can have, above float32 rounding of a position."""

OPPOSED_COSINE = -0.5
"""Copies whose own normals are further apart than 120 degrees are not welded: they are the two
sides of double-sided geometry (a leaf, a cloth, a card stored as two coincident layers), which
move apart along their own normals. The copies of a split seam or of a hard edge (a cube's corner:
90 degrees) stay together."""


def weld_map(vertices: np.ndarray, faces: np.ndarray | None = None, tolerance: float = WELD_TOLERANCE) -> np.ndarray:
    """The shading group of every vertex: the lowest index of the vertices at its position.

    Args:
        vertices: [V, 3] float positions (any frame: the tolerance is relative to their bounding radius).
        faces: [F, 3] int64; when given, copies whose own area-weighted normals point apart by more than
            :data:`OPPOSED_COSINE` are kept in separate groups (double-sided layers).
        tolerance: the distance, as a fraction of the bounding radius, within which vertices are welded.

    Returns:
        [V] int64 ``weld`` with ``weld[i] <= i`` and ``weld[weld[i]] == weld[i]``; ``weld[i] == i``
        for a vertex alone at its position.
    """
    points = np.asarray(vertices, dtype=np.float64)
    count = len(points)
    identity = np.arange(count, dtype=np.int64)
    if count < 2:
        return identity
    low, high = points.min(0), points.max(0)
    extent = float((high - low).max())
    if not 0 < extent < np.inf:
        return np.zeros(count, dtype=np.int64) if extent == 0 else identity
    points = (points - (low + high) / 2) / extent  # the unit box: huge or tiny coordinates stay in range
    radius = float(np.linalg.norm(points - points.mean(0), axis=1).max())
    pairs = cKDTree(points).query_pairs(tolerance * radius, output_type="ndarray")
    if len(pairs) == 0:
        return identity
    lowest = _lowest_of_groups(pairs, count)
    if faces is None:
        return lowest
    own = _own_normals(points, np.asarray(faces, dtype=np.int64))
    # the side of each copy: with its group's first vertex, or (opposed to it) with the first opposed one
    opposed = (own * own[lowest]).sum(1) < OPPOSED_COSINE
    if not opposed.any():
        return lowest
    side = opposed[pairs[:, 0]] == opposed[pairs[:, 1]]
    return _lowest_of_groups(pairs[side], count)


def _lowest_of_groups(pairs: np.ndarray, count: int) -> np.ndarray:
    """[count] the lowest index of each vertex's connected group under ``pairs`` [P, 2]."""
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(count, count))
    _, labels = connected_components(graph, directed=False)
    lowest = np.full(labels.max() + 1, count, dtype=np.int64)
    np.minimum.at(lowest, labels, np.arange(count, dtype=np.int64))
    return lowest[labels]


def _own_normals(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """[V, 3] each vertex's area-weighted normal over its own faces only (zero where it has none)."""
    cross = np.cross(points[faces[:, 1]] - points[faces[:, 0]], points[faces[:, 2]] - points[faces[:, 0]])
    corners = faces.reshape(-1)
    sums = np.stack([np.bincount(corners, np.repeat(cross[:, axis], 3), minlength=len(points)) for axis in range(3)], 1)
    length = np.linalg.norm(sums, axis=1, keepdims=True)
    return np.divide(sums, length, out=np.zeros_like(sums), where=length > 0)


def welded_counts(weld: np.ndarray) -> tuple[int, int]:
    """``(vertices that share a position with another, positions they share)`` of a weld map."""
    sizes = np.bincount(np.asarray(weld, dtype=np.int64), minlength=len(weld))
    shared = sizes > 1
    return int(sizes[shared].sum()), int(shared.sum())
