"""Consistent winding: every face of a connected surface turned the same way, away from the solid when closed.

Scans, CAD exports and merged parts mix clockwise and counter-clockwise faces; the area-weighted
normals of such a mesh point every way and the displacement follows them. Two faces that share an
edge (two faces exactly, in the welded topology of :mod:`text2mesh.io.weld`) agree when they run
along it in opposite directions. Each connected surface is made to agree with its first face, then
turned to its majority's side when it is open. A closed surface (a shell) faces away from the
material it bounds: outward (positive signed volume) when it lies inside an even number of other
shells, none included, and inward when inside an odd number (the skin of a hollow, a bottle's inner
wall; see :mod:`text2mesh.io.shells`), so a valid cavity keeps its orientation.

trimesh has this repair (``trimesh.repair.fix_winding``), but it walks the faces in Python through
networkx: 37 s on a 328k-face sphere here. This one is array operations (a breadth-first tree from
scipy and pointer jumping along it) and takes a fraction of a second; the tests compare the two.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components

from text2mesh.io.shells import containment_depth

__all__ = ["Orientation", "orient_faces", "orient_shells"]


@dataclass
class Orientation:
    """The faces as :func:`orient_shells` wound them, and what it changed.

    Attributes:
        faces: [F, 3] int64, every re-wound face's last two corners swapped.
        rewound: how many faces were re-wound.
        inner_kept: shells inside an odd number of others (cavities) that already faced inward.
        inner_turned: such shells that faced outward and were turned inward.
    """

    faces: np.ndarray
    rewound: int = 0
    inner_kept: int = 0
    inner_turned: int = 0


def _half_edges(welded: np.ndarray):
    """Directed edges (start, end) of every face corner, the face of each, and whether it has length."""
    start = welded.reshape(-1)
    end = welded[:, [1, 2, 0]].reshape(-1)
    face = np.repeat(np.arange(len(welded), dtype=np.int64), 3)
    return start, end, face, start != end


def orient_faces(vertices: np.ndarray, faces: np.ndarray, weld: np.ndarray) -> tuple[np.ndarray, int]:
    """``(faces, rewound)`` of :func:`orient_shells`."""
    result = orient_shells(vertices, faces, weld)
    return result.faces, result.rewound


def orient_shells(vertices: np.ndarray, faces: np.ndarray, weld: np.ndarray) -> Orientation:
    """Faces re-wound consistently per connected surface, shells by their nesting; a mesh wound so comes back unchanged.

    Args:
        vertices: [V, 3] float positions.
        faces: [F, 3] int64 indices into ``vertices``.
        weld: [V] int64 shading groups (:func:`text2mesh.io.weld.weld_map`); adjacency is read
            through them, so faces across a split seam count as neighbours.

    Returns:
        The :class:`Orientation`: the faces (the input array itself when none was re-wound) and
        the counts.
    """
    faces = np.asarray(faces, dtype=np.int64)
    count = len(faces)
    if count < 2:
        return Orientation(faces)
    welded = np.asarray(weld, dtype=np.int64)[faces]
    start, end, face, real = _half_edges(welded)
    n = int(welded.max()) + 1
    key = np.minimum(start, end) * n + np.maximum(start, end)
    key = np.where(real, key, -1 - np.arange(len(key)))  # a collapsed edge joins nothing
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    first = np.flatnonzero(np.r_[True, sorted_key[1:] != sorted_key[:-1]])
    sizes = np.diff(np.r_[first, len(key)])
    edge_faces = np.repeat(sizes, sizes)[np.argsort(order)]  # faces on each half-edge's edge
    pair = first[sizes == 2]
    left, right = order[pair], order[pair + 1]
    f, g = face[left], face[right]
    keep = f != g
    f, g = f[keep], g[keep]
    disagree = (start[left] == start[right])[keep]  # the same direction along the shared edge

    adjacency = coo_matrix((np.ones(len(f)), (f, g)), shape=(count, count))
    components, label = connected_components(adjacency, directed=False)
    root_face = np.full(components, count, dtype=np.int64)
    np.minimum.at(root_face, label, np.arange(count))
    # One breadth-first tree over every surface: a virtual node (index count) joins each one's first face.
    tails = np.r_[f, root_face]
    heads = np.r_[g, np.full(components, count)]
    tree = coo_matrix((np.ones(len(tails)), (tails, heads)), shape=(count + 1, count + 1)).tocsr()
    _, parent = breadth_first_order(tree, count, directed=False, return_predecessors=True)
    parent = parent.astype(np.int64)
    parent[count] = count
    # The disagreement along each tree edge (child, parent), looked up among the shared edges.
    low, high = np.minimum(f, g), np.maximum(f, g)
    pair_key = low * (count + 1) + high
    sort = np.argsort(pair_key)
    child = np.arange(count)
    query = np.minimum(child, parent[:count]) * (count + 1) + np.maximum(child, parent[:count])
    found = np.clip(np.searchsorted(pair_key[sort], query), 0, max(len(sort) - 1, 0))
    flips = np.zeros(count + 1, dtype=bool)
    if len(sort):
        hit = pair_key[sort][found] == query
        flips[:count] = hit & disagree[sort][found]
    # Pointer jumping: after k rounds each face knows the parity of its path 2^k edges up the tree.
    while (parent != count).any():
        flips = flips ^ flips[parent]
        parent = parent[parent]
        parent[count] = count
    flips = flips[:count]

    closed = np.bincount(label, weights=(edge_faces != 2).reshape(-1, 3).any(1), minlength=components) == 0
    corners = np.asarray(vertices, dtype=np.float64)
    extent = float((corners.max(0) - corners.min(0)).max()) or 1.0
    corners = ((corners - corners.mean(0)) / extent)[faces]  # the unit box: volumes neither overflow nor vanish
    volume = np.einsum("ij,ij->i", corners[:, 0], np.cross(corners[:, 1], corners[:, 2]))
    signed = np.bincount(label, weights=np.where(flips, -volume, volume), minlength=components)
    majority = 2 * np.bincount(label, weights=flips, minlength=components) > np.bincount(label, minlength=components)
    # A shell inside an odd number of shells bounds a hollow: its faces point into it (negative volume).
    inner = closed & (containment_depth(vertices, faces, label, closed) % 2 == 1)
    turn = np.where(closed, (signed < 0) != inner, majority)
    flips ^= turn[label]
    rewound = int(flips.sum())
    kept, turned = int((inner & ~turn).sum()), int((inner & turn).sum())
    if rewound == 0:
        return Orientation(faces, 0, kept, turned)
    result = faces.copy()
    result[flips] = faces[flips][:, [0, 2, 1]]
    return Orientation(result, rewound, kept, turned)
