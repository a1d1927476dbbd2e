"""Repair of a mesh as read: triangulation, validation and clean-up, each step counted.

Non-manifold edges, boundaries and any genus are accepted as they are (real meshes have plenty);
they are only counted. Vertices are never merged: the style field is per vertex, so the file's
vertex order is kept and ``vertex_map`` says where each kept vertex came from.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from text2mesh.errors import MeshError
from text2mesh.io.raw import RawMesh

__all__ = ["RepairReport", "RepairedArrays", "repair", "unique_edges", "TEXTURE_COORDINATES_DROPPED"]

# A triangle whose doubled area is below this fraction of the squared bounding-box diagonal has no
# usable normal and renders as nothing: it is treated as zero-area.
DEGENERATE_RELATIVE_AREA = 1e-12


TEXTURE_COORDINATES_DROPPED = ("texture coordinates not kept: the outputs carry the style as vertex colours "
                               "(PLY, OBJ and GLB without UVs)")

@dataclass
class RepairReport:
    """Counts of every repair step, for the CLI and logs.

    Attributes:
        source: the file (or ``"<arrays>"``) the mesh came from.
        file_vertices: vertices in the file.
        file_faces: polygons in the file (any corner count).
        polygons_triangulated: polygons with more than 3 corners that were fan-triangulated.
        short_faces_removed: faces with fewer than 3 corners (not surfaces).
        degenerate_faces_removed: triangles with a repeated corner or (near) zero area.
        duplicate_faces_removed: triangles over the same three vertices as an earlier one.
        unreferenced_vertices_removed: vertices no remaining face uses.
        edges: distinct edges of the repaired mesh; once it is welded (:func:`~text2mesh.io.mesh.build_mesh`),
            between welded positions, so that the copies of a split seam make one edge.
        nonmanifold_edges: edges shared by more than two faces (kept).
        boundary_edges: edges of exactly one face (kept); a split seam closed by the weld is none.
        normal_fallbacks: vertices whose area-weighted normal vanished and got a fallback.
        notes: format-specific remarks (for example STL corner merging).
        texture_coordinates_dropped: the file had texture coordinates, which are not read or written.
        meshes_merged: surface meshes (scene nodes, archive members) merged into this one with
            their transforms; 0 when the file held one.
        triangle_strips: triangle strips decoded into triangles (PLY ``tristrips``).
        vertices_welded: vertices that share their position with another (split seams) and face
            the same way; they keep their entries and share one normal, colour and displacement.
        welded_positions: the positions those vertices share.
        faces_rewound: faces whose winding was reversed to agree with their neighbours (and, on
            closed shells, to face away from the material: outward, or inward for a cavity).
        inner_shells_kept: closed shells inside an odd number of others (the skin of a hollow, a
            bottle's inner wall) that already faced inward, into the hollow, and were kept so.
        inner_shells_turned: such shells that faced outward and were turned inward.
    """

    source: str
    file_vertices: int = 0
    file_faces: int = 0
    polygons_triangulated: int = 0
    short_faces_removed: int = 0
    degenerate_faces_removed: int = 0
    duplicate_faces_removed: int = 0
    unreferenced_vertices_removed: int = 0
    edges: int = 0
    nonmanifold_edges: int = 0
    boundary_edges: int = 0
    normal_fallbacks: int = 0
    notes: list[str] = field(default_factory=list)
    texture_coordinates_dropped: bool = False
    meshes_merged: int = 0
    triangle_strips: int = 0
    vertices_welded: int = 0
    welded_positions: int = 0
    faces_rewound: int = 0
    inner_shells_kept: int = 0
    inner_shells_turned: int = 0

    def lines(self) -> list[str]:
        """The report as human-readable lines, one per step."""
        share = 100.0 * self.nonmanifold_edges / max(self.edges, 1)
        lines = [f"read {self.file_vertices} vertices and {self.file_faces} faces from {self.source}"]
        if self.meshes_merged:
            lines.append(f"merged {self.meshes_merged} meshes (scene nodes or archive members) with their transforms")
        if self.triangle_strips:
            lines.append(f"decoded {self.triangle_strips} triangle strips into triangles")
        lines += [
            f"triangulated {self.polygons_triangulated} polygons with more than 3 corners",
            f"removed {self.short_faces_removed} faces with fewer than 3 corners",
            f"removed {self.degenerate_faces_removed} degenerate (zero-area) faces",
            f"removed {self.duplicate_faces_removed} duplicate faces",
            f"removed {self.unreferenced_vertices_removed} unreferenced vertices",
            f"kept {self.nonmanifold_edges} non-manifold edges ({share:.1f}% of {self.edges}) "
            f"and {self.boundary_edges} boundary edges",
            f"welded {self.vertices_welded} vertices at {self.welded_positions} shared positions for shading "
            "(kept in the file's order, one normal and one displacement per position)",
            f"re-wound {self.faces_rewound} faces to agree with their neighbours (closed shells outward, "
            "cavities inward)",
        ]
        if self.inner_shells_kept or self.inner_shells_turned:
            lines.append(_inner_shells_line(self.inner_shells_kept, self.inner_shells_turned))
        lines += [f"normals recomputed (area-weighted); {self.normal_fallbacks} vertices needed a fallback"]
        if self.texture_coordinates_dropped:
            lines.append(TEXTURE_COORDINATES_DROPPED)
        return lines + list(self.notes)


def _inner_shells_line(kept: int, turned: int) -> str:
    """The report line on cavities: the inner shells kept facing inward and those turned inward."""
    def shells(n: int) -> str:
        return f"{n} inner shell" + ("" if n == 1 else "s")

    done = ([f"kept {shells(kept)} facing inward"] if kept else []) + ([f"turned {shells(turned)} inward"] if turned else [])
    return (" and ".join(done) + " (a closed shell inside an odd number of others bounds a cavity: "
            "its faces point into the hollow)")


@dataclass
class RepairedArrays:
    """A repaired triangle mesh in the file's frame.

    Attributes:
        vertices: [V, 3] float64, the kept vertices in file order.
        faces: [F, 3] int64 into ``vertices``.
        colors: [V, 3] float32 or None.
        vertex_map: [V] int64, index of each kept vertex in the file's vertex list.
        report: the counts of every step.
        face_map: [F] int64, index of each triangle's polygon in the file's face list.
    """

    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray | None
    vertex_map: np.ndarray
    report: RepairReport
    face_map: np.ndarray


def unique_edges(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distinct undirected edges of a triangle mesh.

    Args:
        faces: [F, 3] int64.

    Returns:
        ``(edges [E, 2] int64 with edges[:, 0] < edges[:, 1], counts [E] int64 faces per edge,
        face_edge [F, 3] int64 index of edge (0-1, 1-2, 2-0) of each face)``.
    """
    faces = np.asarray(faces, dtype=np.int64)
    pairs = np.sort(np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], 1).reshape(-1, 2), 1)
    if len(pairs) == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0, np.int64), np.zeros((0, 3), np.int64)
    n = int(pairs.max()) + 1
    keys = pairs[:, 0] * n + pairs[:, 1]
    unique_keys, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    edges = np.stack([unique_keys // n, unique_keys % n], 1)
    return edges, counts.astype(np.int64), inverse.reshape(-1, 3).astype(np.int64)


def _triangulate(face_sizes: np.ndarray, corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fan-triangulate polygons with >= 3 corners: ``(triangles [T, 3] int64, polygon of each [T] int64)``,
    T = sum(n - 2)."""
    offsets = np.cumsum(face_sizes) - face_sizes
    usable = face_sizes >= 3
    triangles_per_face = np.where(usable, face_sizes - 2, 0)
    total = int(triangles_per_face.sum())
    face_of = np.repeat(np.arange(len(face_sizes)), triangles_per_face)
    first = np.cumsum(triangles_per_face) - triangles_per_face
    local = np.arange(total) - np.repeat(first, triangles_per_face)
    start = offsets[face_of]
    return np.stack([corners[start], corners[start + 1 + local], corners[start + 2 + local]], 1), face_of


def _first_unique_rows(faces: np.ndarray) -> np.ndarray:
    """Boolean mask keeping the first triangle of each distinct corner set (orientation ignored)."""
    ordered = np.sort(faces, axis=1)
    n = int(ordered.max()) + 1 if len(ordered) else 1
    if n < 2**21:  # n**3 fits in int64: one integer key per triangle
        keys = (ordered[:, 0] * n + ordered[:, 1]) * n + ordered[:, 2]
        _, first = np.unique(keys, return_index=True)
    else:
        _, first = np.unique(ordered, axis=0, return_index=True)
    keep = np.zeros(len(faces), dtype=bool)
    keep[first] = True
    return keep


def repair(raw: RawMesh, source: str, max_faces: int) -> RepairedArrays:
    """Validate and clean a mesh as read; raise :class:`MeshError` on what cannot be repaired.

    Args:
        raw: the file's vertices and polygons.
        source: the file name for messages.
        max_faces: the largest triangle count accepted.
    """
    vertices = np.asarray(raw.vertices, dtype=np.float64).reshape(-1, 3)
    sizes = np.asarray(raw.face_sizes, dtype=np.int64).reshape(-1)
    corners = np.asarray(raw.corners, dtype=np.int64).reshape(-1)
    report = RepairReport(source=source, file_vertices=len(vertices), file_faces=len(sizes), notes=list(raw.notes),
                          texture_coordinates_dropped=bool(raw.texture_coordinates),
                          meshes_merged=raw.meshes if raw.meshes > 1 else 0, triangle_strips=raw.strips)
    if len(vertices) == 0:
        raise MeshError(f"{source}: no vertices found; check that it is a mesh file in the format its name says")
    if len(sizes) == 0:
        raise MeshError(f"{source}: {len(vertices)} vertices but no faces (a point cloud or lines?); "
                        "reconstruct or export a triangle surface first")
    if len(sizes) > max_faces:
        raise MeshError(f"{source}: {len(sizes)} faces exceed the limit of {max_faces}; "
                        f"raise it with --max-faces {len(sizes)} or decimate the mesh")
    negative = int((corners < 0).sum())
    if negative:
        raise MeshError(f"{source}: {negative} face indices are negative; the file is corrupt, re-export it")
    past = int((corners >= len(vertices)).sum())
    if past:
        raise MeshError(f"{source}: {past} face indices point past the {len(vertices)} vertices; "
                        "the file is truncated or corrupt, re-export it")
    bad = int((~np.isfinite(vertices)).any(axis=1).sum())
    if bad:
        raise MeshError(f"{source}: {bad} vertices are NaN or infinite; fix or delete them in a mesh editor")

    report.short_faces_removed = int((sizes < 3).sum())
    report.polygons_triangulated = int((sizes > 3).sum()) + raw.polygons
    faces, face_map = _triangulate(sizes, corners)
    if len(faces) > max_faces:
        raise MeshError(f"{source}: {len(faces)} triangles exceed the limit of {max_faces}; "
                        f"raise it with --max-faces {len(faces)} or decimate the mesh")

    if len(faces):
        mask = np.zeros(len(vertices), dtype=bool)
        mask[faces.reshape(-1)] = True
        used = vertices[mask]
        center, extent = (used.max(0) + used.min(0)) / 2, float(np.abs(used.max(0) - used.min(0)).max())
        # Measured in the unit box so that huge or tiny coordinates neither overflow nor underflow.
        with np.errstate(over="ignore", invalid="ignore"):  # unreferenced far-away vertices do not matter
            unit = np.where(mask[:, None], (vertices - center) / (extent if extent > 0 else 1.0), 0.0)
        a, b, c = unit[faces[:, 0]], unit[faces[:, 1]], unit[faces[:, 2]]
        doubled_area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
        diagonal = float(np.linalg.norm(unit[mask].max(0) - unit[mask].min(0)))
        repeated = (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 2] == faces[:, 0])
        degenerate = repeated | (doubled_area <= DEGENERATE_RELATIVE_AREA * diagonal**2)
        report.degenerate_faces_removed = int(degenerate.sum())
        faces, face_map = faces[~degenerate], face_map[~degenerate]
    if len(faces) == 0:
        raise MeshError(f"{source}: none of its {len(sizes)} faces has a non-zero area; "
                        "check the file in a mesh editor")
    unique = _first_unique_rows(faces)
    report.duplicate_faces_removed = int((~unique).sum())
    faces, face_map = faces[unique], face_map[unique]

    referenced = np.zeros(len(vertices), dtype=bool)
    referenced[faces.reshape(-1)] = True
    vertex_map = np.flatnonzero(referenced).astype(np.int64)
    report.unreferenced_vertices_removed = int(len(vertices) - len(vertex_map))
    new_index = np.cumsum(referenced) - 1
    faces = new_index[faces].astype(np.int64)

    _, counts, _ = unique_edges(faces)
    report.edges = int(len(counts))
    report.nonmanifold_edges = int((counts > 2).sum())
    report.boundary_edges = int((counts == 1).sum())
    colors = None if raw.colors is None else np.asarray(raw.colors, dtype=np.float32)[vertex_map]
    return RepairedArrays(vertices[vertex_map], faces, colors, vertex_map, report, face_map.astype(np.int64))
