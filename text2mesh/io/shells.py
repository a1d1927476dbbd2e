"""Which closed shells of a mesh lie inside which: the nesting that decides where a shell faces.

A solid's boundary may be several closed shells: a hollowed print is an outer skin and an inner
one around the hollow, a bottle has an outer and an inner wall. The material lies between them,
so a shell inside an odd number of others bounds a cavity and faces inward, into the hollow; one
inside an even number (none included) faces outward.

Containment is tested by casting rays (Open3D's Embree scene) from points of one shell and
counting how often each other shell is crossed: odd means inside. A ray that grazes an edge or a
vertex may count a crossing twice, so each point casts three rays in unrelated directions and the
majority decides. A shell counts as inside another only when every sampled point of it is: a part
that pokes out of another (an eye from a head, two overlapping parts of an assembly) is visible
outside it and keeps facing outward.
"""

from __future__ import annotations

import numpy as np

__all__ = ["containment_depth", "SAMPLES_PER_SHELL"]

SAMPLES_PER_SHELL = 256
"""Vertices of a shell tested for containment, evenly spread over its vertex list, besides its
extreme vertices along 13 directions; a shell with fewer is tested at every vertex."""

# Three unit directions that no axis-aligned or diagonal grid edge runs along (fixed: deterministic).
_DIRECTIONS = np.array([[0.5734, 0.3516, 0.7398], [-0.6102, 0.7263, -0.3165], [0.2287, -0.8814, -0.4133]])
_DIRECTIONS /= np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)

# The axes, face diagonals and body diagonals (one of each opposite pair): a poking-out part holds
# the shell's extreme vertex along some direction near its protrusion.
_EXTREMES = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -1, 0], [1, 0, 1], [1, 0, -1], [0, 1, 1],
                      [0, 1, -1], [1, 1, 1], [1, 1, -1], [1, -1, 1], [-1, 1, 1]], dtype=np.float64)

# Above this many closed shells the all-pairs bounding-box prefilter costs more than it saves.
_PREFILTER_SHELLS = 20000


def containment_depth(vertices: np.ndarray, faces: np.ndarray, label: np.ndarray, closed: np.ndarray) -> np.ndarray:
    """For every component, how many of the closed components enclose it.

    Args:
        vertices: [V, 3] float positions.
        faces: [F, 3] int64 indices into ``vertices``.
        label: [F] int64 the component of each face, 0 .. C - 1.
        closed: [C] bool, which components are closed shells (only those can enclose; an open
            component gets depth 0 and encloses nothing).

    Returns:
        [C] int64 depth: 0 for a shell inside no other, 1 for one inside one other (a cavity), ...
    """
    closed = np.asarray(closed, dtype=bool)
    depth = np.zeros(len(closed), dtype=np.int64)
    shells = np.flatnonzero(closed)
    count = len(shells)
    if count < 2:
        return depth
    faces, label = np.asarray(faces, dtype=np.int64), np.asarray(label, dtype=np.int64)
    points = np.asarray(vertices, dtype=np.float64)
    referenced = np.zeros(len(points), dtype=bool)
    referenced[faces.reshape(-1)] = True
    low, high = points[referenced].min(0), points[referenced].max(0)
    with np.errstate(over="ignore", invalid="ignore"):  # unreferenced far-away vertices do not matter
        points = (points - (low + high) / 2) / (float((high - low).max()) or 1.0)  # the unit box: float32 suffices
    index_of = np.full(len(closed), -1, dtype=np.int64)
    index_of[shells] = np.arange(count)
    shell_faces = index_of[label] >= 0
    order = np.argsort(index_of[label][shell_faces], kind="stable")
    grouped = faces[shell_faces][order]  # the closed shells' faces, shell by shell
    starts = np.r_[0, np.cumsum(np.bincount(index_of[label][shell_faces], minlength=count))[:-1]]
    a, b, c = points[grouped[:, 0]], points[grouped[:, 1]], points[grouped[:, 2]]
    boxes = np.stack([np.minimum.reduceat(np.minimum(np.minimum(a, b), c), starts),
                      np.maximum.reduceat(np.maximum(np.maximum(a, b), c), starts)], 1)
    members = np.split(grouped, starts[1:])
    pairs = _box_candidates(boxes)
    if pairs is not None and len(pairs) == 0:
        return depth
    containers = np.arange(count) if pairs is None else np.unique(pairs[:, 1])
    tested = np.arange(count) if pairs is None else np.unique(pairs[:, 0])
    import open3d as o3d  # only meshes with shells that may nest pay for the import

    scene = o3d.t.geometry.RaycastingScene()
    shell_of_geometry = np.zeros(len(containers), dtype=np.int64)
    for index in containers:
        used, local = np.unique(members[index], return_inverse=True)
        geometry = scene.add_triangles(points[used].astype(np.float32), local.reshape(-1, 3).astype(np.uint32))
        shell_of_geometry[geometry] = index
    samples = [_samples(points, members[index]) for index in tested]
    owner = np.repeat(tested, [len(s) for s in samples])  # the shell each sample point belongs to
    origins = np.concatenate(samples)
    directions = len(_DIRECTIONS)
    rays = np.concatenate([np.repeat(origins, directions, 0), np.tile(_DIRECTIONS, (len(origins), 1))], 1)
    hits = scene.list_intersections(o3d.core.Tensor(rays.astype(np.float32)))
    ray = hits["ray_ids"].numpy().astype(np.int64)
    crossed = shell_of_geometry[hits["geometry_ids"].numpy().astype(np.int64)]
    # crossings per (ray, shell) -> odd ones -> inside per (point, shell) by the majority of the point's rays
    keys, crossings = np.unique(ray * count + crossed, return_counts=True)
    odd = keys[crossings % 2 == 1]
    point_keys, votes = np.unique(odd // count // directions * count + odd % count, return_counts=True)
    inside = point_keys[2 * votes > directions]
    # a shell is enclosed by another when all its sampled points are inside it
    pair_keys, inside_points = np.unique(owner[inside // count] * count + inside % count, return_counts=True)
    enclosed = pair_keys[inside_points == np.bincount(owner, minlength=count)[pair_keys // count]]
    enclosed = enclosed[enclosed // count != enclosed % count]  # its own surface is no container
    if pairs is not None:
        enclosed = enclosed[np.isin(enclosed, pairs[:, 0] * count + pairs[:, 1])]
    depth[shells] = np.bincount(enclosed // count, minlength=count)
    return depth


def _box_candidates(boxes: np.ndarray) -> np.ndarray | None:
    """[P, 2] (inner, outer) shells whose bounding box lies within the other's ([S, 2, 3] boxes in the
    unit box); None: too many shells to compare every pair, every pair is a candidate."""
    count = len(boxes)
    if count > _PREFILTER_SHELLS:
        return None
    slack = 1e-9  # coincident box sides count as within
    pairs = []
    for start in range(0, count, 1024):  # [1024, S] comparisons at a time
        chunk = boxes[start:start + 1024]
        within = ((chunk[:, None, 0] >= boxes[None, :, 0] - slack).all(-1)
                  & (chunk[:, None, 1] <= boxes[None, :, 1] + slack).all(-1))
        rows, columns = np.nonzero(within)
        pairs.append(np.stack([rows + start, columns], 1))
    pairs = np.concatenate(pairs).astype(np.int64)
    return pairs[pairs[:, 0] != pairs[:, 1]]


def _samples(points: np.ndarray, shell_faces: np.ndarray) -> np.ndarray:
    """[N, 3] points of one shell to test: its extreme vertices and an even spread of the others."""
    used = np.unique(shell_faces)
    if len(used) > SAMPLES_PER_SHELL:
        spread = used[np.linspace(0, len(used) - 1, SAMPLES_PER_SHELL).astype(np.int64)]
        reach = points[used] @ _EXTREMES.T
        extremes = used[np.r_[reach.argmax(0), reach.argmin(0)]]
        used = np.unique(np.r_[spread, extremes])
    return points[used]
