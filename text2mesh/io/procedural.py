"""Procedurally made triangle meshes: test fixtures, examples and demo-encoder training shapes.

Every function returns ``(vertices [V, 3] float32, faces [F, 3] int64)`` with counter-clockwise
(outward-facing) triangles, roughly inside the unit cube centred at the origin, +y up.
"""

from __future__ import annotations

import numpy as np

__all__ = ["uv_sphere", "icosphere", "torus", "cube", "surface_of_revolution", "vase", "nonmanifold_fan", "parts_obj", "banded_sphere", "SHAPES"]


def _grid_faces(rows: int, cols: int, wrap_cols: bool) -> np.ndarray:
    """Two triangles per cell of a ``rows x cols`` vertex grid (row-major indices)."""
    r, c = np.meshgrid(np.arange(rows - 1), np.arange(cols if wrap_cols else cols - 1), indexing="ij")
    c_next = (c + 1) % cols
    a, b = r * cols + c, r * cols + c_next
    d, e = (r + 1) * cols + c, (r + 1) * cols + c_next
    return np.concatenate([np.stack([a, d, b], -1), np.stack([b, d, e], -1)], 0).reshape(-1, 3).astype(np.int64)


def uv_sphere(rings: int = 24, segments: int = 48, radius: float = 0.5):
    """A latitude/longitude sphere with single pole vertices."""
    theta = np.linspace(0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(t) * np.cos(p), np.cos(t), -np.sin(t) * np.sin(p)], -1).reshape(-1, 3)
    vertices = np.concatenate([[[0, 1, 0]], ring, [[0, -1, 0]]]) * radius
    body = _grid_faces(rings - 1, segments, wrap_cols=True) + 1
    j = np.arange(segments)
    top = np.stack([np.zeros(segments, int), 1 + j, 1 + (j + 1) % segments], -1)
    last = len(vertices) - 1
    base = 1 + (rings - 2) * segments
    bottom = np.stack([np.full(segments, last), base + (j + 1) % segments, base + j], -1)
    return vertices.astype(np.float32), np.concatenate([top, body, bottom]).astype(np.int64)


def icosphere(subdivisions: int = 3, radius: float = 0.5):
    """A sphere from a repeatedly 4-split icosahedron (near-uniform triangles)."""
    g = (1 + 5**0.5) / 2
    v = np.array(
        [[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g],
         [0, -1, -g], [0, 1, -g], [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]], dtype=np.float64)
    f = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
         [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
         [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.int64)
    for _ in range(subdivisions):
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        unique, inverse = np.unique(edges, axis=0, return_inverse=True)
        mids = len(v) + inverse.reshape(3, -1).T  # per face: mid of edge 01, 12, 20
        v = np.concatenate([v, (v[unique[:, 0]] + v[unique[:, 1]]) / 2])
        a, b, c = f.T
        ab, bc, ca = mids.T
        f = np.concatenate([np.stack(x, -1) for x in ([a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca])])
    v = v / np.linalg.norm(v, axis=1, keepdims=True) * radius
    return v.astype(np.float32), f.astype(np.int64)


def torus(major: float = 0.35, minor: float = 0.15, rings: int = 48, segments: int = 24):
    """A ring torus around the y axis."""
    u = np.linspace(0, 2 * np.pi, rings, endpoint=False)
    w = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    uu, ww = np.meshgrid(u, w, indexing="ij")
    r = major + minor * np.cos(ww)
    vertices = np.stack([r * np.cos(uu), minor * np.sin(ww), -r * np.sin(uu)], -1).reshape(-1, 3)
    cols = segments  # both directions wrap around
    r_idx, c_idx = np.meshgrid(np.arange(rings), np.arange(cols), indexing="ij")
    r_next, c_next = (r_idx + 1) % rings, (c_idx + 1) % cols
    a, b = r_idx * cols + c_idx, r_idx * cols + c_next
    d, e = r_next * cols + c_idx, r_next * cols + c_next
    faces = np.concatenate([np.stack([a, d, b], -1), np.stack([b, d, e], -1)]).reshape(-1, 3)
    return vertices.astype(np.float32), faces.astype(np.int64)


def cube(size: float = 0.8):
    """An axis-aligned cube of 8 vertices and 12 large triangles."""
    h = size / 2
    vertices = np.array([[x, y, z] for x in (-h, h) for y in (-h, h) for z in (-h, h)], dtype=np.float32)
    faces = np.array(
        [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
         [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], dtype=np.int64)
    return vertices, faces


def surface_of_revolution(profile_radius: np.ndarray, heights: np.ndarray, segments: int = 48, caps: bool = True):
    """Revolve a profile ``radius(height)`` around the y axis, optionally closing both ends."""
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    rr, pp = np.meshgrid(np.asarray(profile_radius, float), phi, indexing="ij")
    yy = np.repeat(np.asarray(heights, float)[:, None], segments, 1)
    vertices = np.stack([rr * np.cos(pp), yy, -rr * np.sin(pp)], -1).reshape(-1, 3)
    rows = len(heights)
    faces = _grid_faces(rows, segments, wrap_cols=True)
    if heights[-1] > heights[0]:  # a bottom-to-top profile winds inward: flip to face outward
        faces = faces[:, [0, 2, 1]]
    parts = [vertices]
    if caps:
        j = np.arange(segments)
        bottom_c, top_c = len(vertices), len(vertices) + 1
        parts.append([[0, heights[0], 0], [0, heights[-1], 0]])
        top_row = (rows - 1) * segments
        cap_faces = np.concatenate([
            np.stack([np.full(segments, bottom_c), (j + 1) % segments, j], -1),
            np.stack([np.full(segments, top_c), top_row + j, top_row + (j + 1) % segments], -1)])
        faces = np.concatenate([faces, cap_faces])
    return np.concatenate(parts).astype(np.float32), faces.astype(np.int64)


def vase(rows: int = 40, segments: int = 48):
    """A vase: a closed surface of revolution with a belly, a neck and a lip."""
    t = np.linspace(0, 1, rows)
    radius = 0.22 + 0.16 * np.sin(np.pi * t * 1.3) - 0.08 * np.exp(-((t - 0.85) / 0.08) ** 2) + 0.05 * t**6
    return surface_of_revolution(radius, t - 0.5, segments)


def nonmanifold_fan(blades: int = 3, size: float = 0.8):
    """``blades`` quads sharing one edge (along y): a non-manifold edge shared by 2*blades faces."""
    h = size / 2
    vertices = [[0, -h, 0], [0, h, 0]]
    faces = []
    for k in range(blades):
        angle = np.pi * k / blades
        direction = np.array([np.cos(angle), 0, -np.sin(angle)]) * h
        i = len(vertices)
        vertices += [(np.array([0, -h, 0]) + direction).tolist(), (np.array([0, h, 0]) + direction).tolist()]
        faces += [[0, i, i + 1], [0, i + 1, 1]]
    return np.array(vertices, np.float32), np.array(faces, np.int64)


SHAPES = {
    "sphere": icosphere,
    "cube": cube,
    "torus": torus,
    "vase": vase,
}


def parts_obj(vertices: np.ndarray, faces: np.ndarray, labels: np.ndarray, names: list[str]) -> str:
    """The text of an OBJ file of one vertex list whose faces are grouped: face ``i`` under ``g names[labels[i]]``.

    Args:
        vertices: [V, 3] float.
        faces: [F, 3] int, 0-based.
        labels: [F] int, each face's index into ``names``.
        names: the group names.
    """
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in np.asarray(vertices, dtype=np.float64)]
    faces, labels = np.asarray(faces, dtype=np.int64) + 1, np.asarray(labels)
    for index, name in enumerate(names):
        lines.append(f"g {name}")
        lines += [f"f {a} {b} {c}" for a, b, c in faces[labels == index]]
    return "\n".join(lines) + "\n"


def banded_sphere(subdivisions: int = 3, edge: float = 1 / 3):
    """An icosphere cut into three groups by face centre along x: ``(vertices, faces, labels [F], names)``,
    "left" below ``-edge`` (of the radius), "right" above ``edge``, "middle" between; the groups
    share their border vertices, and every group shows from the side views of the anchor search."""
    vertices, faces = icosphere(subdivisions)
    across = vertices[faces].mean(axis=1)[:, 0] / 0.5
    labels = np.where(across < -edge, 0, np.where(across > edge, 2, 1))
    return vertices, faces, labels, ["left", "middle", "right"]
