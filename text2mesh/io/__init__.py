"""Meshes in and out: loading, repair, normalization, subdivision and export."""

from text2mesh.io.files import atomic_write, load_mesh, save_mesh
from text2mesh.io.mesh import Mesh, Normalization, fit_unit_sphere, mesh_from_arrays, vertex_normals
from text2mesh.io.repair import RepairReport
from text2mesh.io.statistics import MeshStatistics, mesh_statistics
from text2mesh.io.subdivide import subdivide_barycentric, subdivide_midpoint, subdivide_to_edge_length

__all__ = [
    "Mesh", "Normalization", "RepairReport", "MeshStatistics", "atomic_write", "fit_unit_sphere", "load_mesh",
    "mesh_from_arrays", "save_mesh", "vertex_normals", "mesh_statistics", "subdivide_barycentric", "subdivide_midpoint",
    "subdivide_to_edge_length",
]
