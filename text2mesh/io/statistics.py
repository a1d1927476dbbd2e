"""Mesh statistics and the ``info`` command's report."""

from __future__ import annotations

import json
import sys
from dataclasses import asdict, dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from text2mesh.errors import MeshError
from text2mesh.io.files import load_mesh
from text2mesh.io.mesh import Mesh
from text2mesh.io.repair import unique_edges

__all__ = ["MeshStatistics", "mesh_statistics", "outward_closed", "run_info"]


@dataclass
class MeshStatistics:
    """Geometry and topology of a mesh, measured in the input file's frame.

    Attributes:
        vertices: vertex count.
        faces: triangle count.
        edges: distinct edge count.
        bounds_min: [3] smallest coordinates.
        bounds_max: [3] largest coordinates.
        surface_area: sum of the triangle areas.
        edge_length_min, edge_length_mean, edge_length_max: over the distinct edges.
        nonmanifold_edges: edges of more than two faces.
        boundary_edges: edges of one face.
        components: connected pieces (through shared vertices).
        euler_characteristic: V - E + F.
    """

    vertices: int
    faces: int
    edges: int
    bounds_min: list[float]
    bounds_max: list[float]
    surface_area: float
    edge_length_min: float
    edge_length_mean: float
    edge_length_max: float
    nonmanifold_edges: int
    boundary_edges: int
    components: int
    euler_characteristic: int

    def lines(self) -> list[str]:
        """Human-readable lines."""
        low = ", ".join(f"{x:.6g}" for x in self.bounds_min)
        high = ", ".join(f"{x:.6g}" for x in self.bounds_max)
        return [
            f"vertices: {self.vertices}",
            f"faces: {self.faces}",
            f"edges: {self.edges}",
            f"bounds: [{low}] to [{high}]",
            f"surface area: {self.surface_area:.6g}",
            f"edge length: min {self.edge_length_min:.6g}, mean {self.edge_length_mean:.6g}, max {self.edge_length_max:.6g}",
            f"non-manifold edges: {self.nonmanifold_edges}",
            f"boundary edges: {self.boundary_edges}",
            f"connected components: {self.components}",
            f"euler characteristic: {self.euler_characteristic}",
        ]


def mesh_statistics(mesh: Mesh) -> MeshStatistics:
    """Measure ``mesh`` in its original frame (``mesh.normalization`` undone).

    Args:
        mesh: a :class:`Mesh` with at least one face.
    """
    if not isinstance(mesh, Mesh):
        raise MeshError(f"expected a Mesh, got {type(mesh).__name__}")
    vertices = mesh.normalization.to_original(mesh.vertices)
    faces = mesh.faces
    if len(faces) == 0:
        raise MeshError("the mesh has no faces; statistics need at least one triangle")
    edges, counts, _ = unique_edges(faces)
    lengths = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    area = 0.5 * np.linalg.norm(np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                                         vertices[faces[:, 2]] - vertices[faces[:, 0]]), axis=1).sum()

    n = len(vertices)
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    components, _ = connected_components(graph, directed=False)
    return MeshStatistics(
        vertices=n, faces=len(faces), edges=len(edges),
        bounds_min=vertices.min(0).tolist(), bounds_max=vertices.max(0).tolist(),
        surface_area=float(area), edge_length_min=float(lengths.min()), edge_length_mean=float(lengths.mean()),
        edge_length_max=float(lengths.max()), nonmanifold_edges=int((counts > 2).sum()),
        boundary_edges=int((counts == 1).sum()), components=int(components),
        euler_characteristic=int(n - len(edges) + len(faces)))


def outward_closed(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether every component of the mesh is closed, consistently wound and wound outwards.

    Then a camera outside the mesh sees only faces wound counter-clockwise towards it, so a
    renderer may drop the others (back-face culling) without changing the image.

    Args:
        vertices: ``[V, 3]`` float positions; faces: ``[F, 3]`` int64 indices.
    """
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        return False
    n = int(faces.max()) + 1
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    keys = np.sort(directed[:, 0] * n + directed[:, 1])
    # Each directed edge exactly once, and its reverse exactly once: closed and consistently wound.
    if (np.diff(keys) == 0).any() or not np.array_equal(keys, np.sort(directed[:, 1] * n + directed[:, 0])):
        return False
    corners = np.asarray(vertices, dtype=np.float64)[faces]
    volumes = np.einsum("ij,ij->i", corners[:, 0], np.cross(corners[:, 1], corners[:, 2]))
    graph = coo_matrix((np.ones(len(directed)), (directed[:, 0], directed[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    # Signed volume per component: positive when that shell is wound outwards.
    shell = labels[faces[:, 0]]
    return bool((np.bincount(shell, weights=volumes)[np.unique(shell)] > 0).all())


COARSE_VERTICES = 5000
"""Fewer vertices than this carry little detail: the style is one colour and displacement per vertex."""
COARSE_EDGE = 0.1
"""Edges longer than this fraction of the bounding radius (about the vertex mean) are coarse."""


def coarse_hint(mesh: Mesh) -> str | None:
    """A hint naming the subdivision flags when ``mesh`` is too coarse to carry detail, else None."""
    vertices = mesh.normalization.to_original(mesh.vertices)
    radius = float(np.linalg.norm(vertices - vertices.mean(0), axis=1).max()) or 1.0
    edges, _, _ = unique_edges(mesh.faces)
    longest = float(np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1).max()) / radius
    if len(vertices) >= COARSE_VERTICES and longest <= COARSE_EDGE:
        return None
    return (f"coarse for a style field ({len(vertices)} vertices, longest edge {longest:.2f} of the bounding radius): "
            f"stylize it with --subdivide 1 (3x the faces) or --max-edge-length {COARSE_EDGE / 2:g}")


def run_info(path: str, *, max_faces: int, as_json: bool, stream=None) -> int:
    """Load ``path`` and print its statistics and repair report (text or one JSON object).

    Returns:
        The exit status (0).
    """
    stream = stream or sys.stdout
    mesh = load_mesh(path, max_faces=max_faces, frame="box")
    statistics = mesh_statistics(mesh)
    if as_json:
        json.dump({"file": str(path), "statistics": asdict(statistics), "repair": asdict(mesh.report),
                   "hint": coarse_hint(mesh),
                   "normalization": {"center": mesh.normalization.center.tolist(), "scale": mesh.normalization.scale}},
                  stream, indent=2)
        stream.write("\n")
        return 0
    stream.write(f"{path}\n")
    for line in statistics.lines():
        stream.write(f"  {line}\n")
    stream.write("repair:\n")
    for line in mesh.report.lines():
        stream.write(f"  {line}\n")
    hint = coarse_hint(mesh)
    if hint is not None:
        stream.write(f"hint: {hint}\n")
    return 0
