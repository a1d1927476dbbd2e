"""Meshes in and out: loading, repair, normalization, subdivision and export.

Names are resolved on first use, so that importing a light module of this package (the command
line's ``--help`` reads ``text2mesh.io.mesh.DEFAULT_MAX_FACES``) does not import trimesh.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from text2mesh._lazy import lazy_exports

__all__ = [
    "Mesh", "Normalization", "RepairReport", "MeshStatistics", "atomic_write", "reframe", "load_mesh",
    "mesh_from_arrays", "save_mesh", "vertex_normals", "mesh_statistics", "subdivide_barycentric", "subdivide_midpoint",
    "subdivide_to_edge_length",
]

_HOMES = {
    "atomic_write": "text2mesh.io.files", "load_mesh": "text2mesh.io.files", "save_mesh": "text2mesh.io.files",
    "Mesh": "text2mesh.io.mesh", "Normalization": "text2mesh.io.mesh", "reframe": "text2mesh.io.mesh",
    "mesh_from_arrays": "text2mesh.io.mesh", "vertex_normals": "text2mesh.io.mesh",
    "RepairReport": "text2mesh.io.repair",
    "MeshStatistics": "text2mesh.io.statistics", "mesh_statistics": "text2mesh.io.statistics",
    "subdivide_barycentric": "text2mesh.io.subdivide", "subdivide_midpoint": "text2mesh.io.subdivide",
    "subdivide_to_edge_length": "text2mesh.io.subdivide",
}

if TYPE_CHECKING:
    from text2mesh.io.files import atomic_write, load_mesh, save_mesh
    from text2mesh.io.mesh import Mesh, Normalization, mesh_from_arrays, reframe, vertex_normals
    from text2mesh.io.repair import RepairReport
    from text2mesh.io.statistics import MeshStatistics, mesh_statistics
    from text2mesh.io.subdivide import subdivide_barycentric, subdivide_midpoint, subdivide_to_edge_length

__getattr__, __dir__ = lazy_exports(__name__, _HOMES, globals())
