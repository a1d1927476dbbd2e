"""Resolution tools: more vertices give the per-vertex style field room for detail.

Both keep every original vertex, in order, and append the new ones (``vertex_map`` -1), so a
field or colours over the original vertices still line up with the first V vertices.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from text2mesh.errors import MeshError
from text2mesh.io.mesh import DEFAULT_MAX_FACES, Mesh, _normals_and_fallbacks
from text2mesh.io.repair import unique_edges
from text2mesh.io.weld import weld_map, welded_counts

__all__ = ["subdivide_barycentric", "subdivide_midpoint", "subdivide_to_edge_length", "edge_length_counts"]


def _check_mesh(mesh) -> None:
    if not isinstance(mesh, Mesh):
        raise MeshError(f"expected a Mesh, got {type(mesh).__name__}; build one with load_mesh or mesh_from_arrays")


def _rebuilt(mesh: Mesh, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None, parents: np.ndarray,
             note: str) -> Mesh:
    """The subdivided mesh; ``parents`` [F'] int64 is each new face's face in ``mesh``."""
    vertices = vertices.astype(np.float32)
    # New vertices on split seams coincide as their edges' ends do: the weld is measured again.
    weld = None if mesh.weld is None else weld_map(vertices, faces)
    normals, fallbacks = _normals_and_fallbacks(vertices, faces, weld)
    report = copy.deepcopy(mesh.report)
    if weld is not None:
        report.vertices_welded, report.welded_positions = welded_counts(weld)
    _, counts, _ = unique_edges(faces if weld is None else weld[faces])  # split seams closed, as on load
    report.edges, report.nonmanifold_edges, report.boundary_edges = len(counts), int((counts > 2).sum()), int((counts == 1).sum())
    report.normal_fallbacks = fallbacks
    report.notes.append(note)
    added = len(vertices) - len(mesh.vertices)
    vertex_map = np.concatenate([mesh.vertex_map, np.full(added, -1, np.int64)])
    face_map = None if mesh.face_map is None else mesh.face_map[parents]
    return Mesh(vertices, faces.astype(np.int64), normals, copy.deepcopy(mesh.normalization), vertex_map, report,
                None if colors is None else colors.astype(np.float32), weld, face_map, mesh.parts)


def _start(mesh: Mesh, iterations) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The checked arguments of a subdivision: float64 vertices, faces, float64 colours or None."""
    _check_mesh(mesh)
    if not isinstance(iterations, int) or isinstance(iterations, bool) or iterations < 1:
        raise MeshError(f"iterations must be a positive integer, got {iterations!r}")
    colors = None if mesh.colors is None else mesh.colors.astype(np.float64)
    return mesh.vertices.astype(np.float64), mesh.faces, colors


def subdivide_barycentric(mesh: Mesh, iterations: int = 1) -> Mesh:
    """Split every triangle into three around a new vertex at its centroid (degree 3), as in the paper.

    Args:
        mesh: the mesh; V vertices, F faces.
        iterations: how many times to split; each multiplies the face count by 3.

    Returns:
        A mesh with V + F (first iteration) vertices and 3F faces; the first V vertices are the
        original ones, colours (if any) are averaged into the new vertices.
    """
    vertices, faces, colors = _start(mesh, iterations)
    parents = np.arange(len(faces), dtype=np.int64)
    for _ in range(iterations):
        parents = np.tile(parents, 3)
        center = len(vertices) + np.arange(len(faces))
        vertices = np.concatenate([vertices, vertices[faces].mean(1)])
        if colors is not None:
            colors = np.concatenate([colors, colors[faces].mean(1)])
        a, b, c = faces.T
        faces = np.concatenate([np.stack([a, b, center], 1), np.stack([b, c, center], 1), np.stack([c, a, center], 1)])
    return _rebuilt(mesh, vertices, faces, colors, parents,
                    f"barycentric subdivision x{iterations}: {len(mesh.faces)} -> {len(faces)} faces")


def subdivide_midpoint(mesh: Mesh, iterations: int = 1) -> Mesh:
    """Split every triangle into four at its edges' midpoints (shared by the two faces of an edge).

    The shape does not change (no smoothing); every edge is halved, so the triangles keep their
    proportions, unlike :func:`subdivide_barycentric`.

    Args:
        mesh: the mesh; V vertices, E edges, F faces.
        iterations: how many times to split; each multiplies the face count by 4.

    Returns:
        A mesh with V + E (first iteration) vertices and 4F faces; the first V vertices are the
        original ones, then one per edge in the order of the sorted edge list; colours (if any)
        are averaged into the midpoints.
    """
    vertices, faces, colors = _start(mesh, iterations)
    parents = np.arange(len(faces), dtype=np.int64)
    for _ in range(iterations):
        parents = np.tile(parents, 4)
        edges, _, face_edge = unique_edges(faces)
        vertices = np.concatenate([vertices, vertices[edges].mean(1)])
        if colors is not None:
            colors = np.concatenate([colors, colors[edges].mean(1)])
        ab, bc, ca = (len(vertices) - len(edges) + face_edge).T
        a, b, c = faces.T
        faces = np.concatenate([np.stack(corners, 1) for corners in ([a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca])])
    return _rebuilt(mesh, vertices, faces, colors, parents,
                    f"midpoint subdivision x{iterations}: {len(mesh.faces)} -> {len(faces)} faces")


def _split_long_edges(vertices, faces, colors, max_length):
    """One pass: split every edge longer than ``max_length`` at its midpoint (shared by all its faces)."""
    edges, _, face_edge = unique_edges(faces)
    long = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1) > max_length
    if not long.any():
        return None
    midpoint = np.full(len(edges), -1, np.int64)
    midpoint[long] = len(vertices) + np.arange(int(long.sum()))
    vertices = np.concatenate([vertices, vertices[edges[long]].mean(1)])
    if colors is not None:
        colors = np.concatenate([colors, colors[edges[long]].mean(1)])
    split = long[face_edge]  # [F, 3]: edge k joins corners k and k + 1
    count = split.sum(1)
    # Rotate each face so that its split pattern is canonical: one split edge at position 0, or
    # the unsplit edge at position 2 when two are split.
    shift = np.where(count == 1, np.argmax(split, 1), np.where(count == 2, (np.argmin(split, 1) + 1) % 3, 0))
    order = (np.arange(3)[None] + shift[:, None]) % 3
    f = np.take_along_axis(faces, order, 1)
    m = np.take_along_axis(midpoint[face_edge], order, 1)
    a, b, c = f.T
    m01, m12, m20 = m.T
    parts = [f[count == 0]]
    selections = [count == 0]  # the faces each block of parts comes from, in order
    one = count == 1
    parts += [np.stack([a, m01, c], 1)[one], np.stack([m01, b, c], 1)[one]]
    two = count == 2
    parts.append(np.stack([m01, b, m12], 1)[two])
    selections += [one, one, two]
    # The remaining quad (a, m01, m12, c) is cut along its shorter diagonal.
    short = np.linalg.norm(vertices[a] - vertices[m12], axis=1) <= np.linalg.norm(vertices[m01] - vertices[c], axis=1)
    use_a, use_m = two & short, two & ~short
    parts += [np.stack([a, m01, m12], 1)[use_a], np.stack([a, m12, c], 1)[use_a],
              np.stack([a, m01, c], 1)[use_m], np.stack([m01, m12, c], 1)[use_m]]
    three = count == 3
    parts += [np.stack(t, 1)[three] for t in ([a, m01, m20], [b, m12, m01], [c, m20, m12], [m01, m12, m20])]
    selections += [use_a, use_a, use_m, use_m] + [three] * 4
    parents = np.concatenate([np.flatnonzero(selection) for selection in selections])
    return vertices, np.concatenate(parts), colors, parents


def _split_to_length(vertices, faces, colors, max_edge_length, max_faces):
    """Split passes until no edge is longer than ``max_edge_length``:
    ``(vertices, faces, colors, parents, passes)``, or None as soon as there are more than ``max_faces`` faces."""
    parents = np.arange(len(faces), dtype=np.int64)
    passes = 0
    while True:
        result = _split_long_edges(vertices, faces, colors, max_edge_length)
        if result is None:
            return vertices, faces, colors, parents, passes
        vertices, faces, colors, split_from = result
        parents = parents[split_from]
        passes += 1
        if len(faces) > max_faces:
            return None


def _check_length(max_edge_length) -> None:
    if not isinstance(max_edge_length, (int, float)) or not math.isfinite(max_edge_length) or max_edge_length <= 0:
        raise MeshError(f"max_edge_length must be a positive number, got {max_edge_length!r}")


def subdivide_to_edge_length(mesh: Mesh, max_edge_length: float, *, max_faces: int = DEFAULT_MAX_FACES) -> Mesh:
    """Split faces until no edge is longer than ``max_edge_length``.

    Each pass splits every too-long edge at its midpoint; the midpoint is shared by all faces
    of that edge (non-manifold ones included), so no cracks open and no vertex is merged.

    Args:
        mesh: the mesh; lengths are measured in its (normalized) vertex units.
        max_edge_length: the target longest edge, > 0.
        max_faces: raise instead of producing more faces than this.

    Returns:
        The refined mesh; the first V vertices are the original ones.
    """
    _check_mesh(mesh)
    _check_length(max_edge_length)
    colors = None if mesh.colors is None else mesh.colors.astype(np.float64)
    result = _split_to_length(mesh.vertices.astype(np.float64), mesh.faces, colors, max_edge_length, max_faces)
    if result is None:
        raise MeshError(f"an edge length of {max_edge_length:g} needs more than {max_faces} faces; "
                        "use a larger edge length or raise --max-faces")
    vertices, faces, colors, parents, passes = result
    return _rebuilt(mesh, vertices, faces, colors, parents,
                    f"split edges longer than {max_edge_length:g} in {passes} passes: {len(mesh.faces)} -> {len(faces)} faces")


def edge_length_counts(mesh: Mesh, max_edge_length: float, *, max_faces: int = DEFAULT_MAX_FACES) -> tuple[int, int] | None:
    """``(vertices, faces)`` of :func:`subdivide_to_edge_length` without building the mesh (no
    weld, no normals), or None when it would make more than ``max_faces`` faces."""
    _check_mesh(mesh)
    _check_length(max_edge_length)
    result = _split_to_length(mesh.vertices.astype(np.float64), mesh.faces, None, max_edge_length, max_faces)
    return None if result is None else (len(result[0]), len(result[1]))
