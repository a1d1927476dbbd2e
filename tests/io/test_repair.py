import numpy as np
import pytest

from tests.common import procedural
from text2mesh.errors import MeshError
from text2mesh.io import RepairReport, mesh_from_arrays

SQUARE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)


def test_clean_mesh_passes_unchanged():
    vertices, faces = procedural.icosphere(2)
    mesh = mesh_from_arrays(vertices, faces, frame=None)
    report = mesh.report
    assert isinstance(report, RepairReport)
    assert (report.file_vertices, report.file_faces) == (len(vertices), len(faces))
    assert report.polygons_triangulated == report.degenerate_faces_removed == report.duplicate_faces_removed == 0
    assert report.unreferenced_vertices_removed == report.boundary_edges == report.nonmanifold_edges == 0
    assert report.edges == len(faces) * 3 // 2
    np.testing.assert_array_equal(mesh.faces, faces)
    np.testing.assert_allclose(mesh.vertices, vertices)


def test_quads_are_triangulated():
    mesh = mesh_from_arrays(SQUARE, np.array([[0, 1, 2, 3]]), frame=None)
    assert mesh.report.polygons_triangulated == 1
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3]])


def test_degenerate_faces_removed_and_counted():
    vertices = np.concatenate([SQUARE, [[2, 0, 0]]]).astype(np.float32)  # 1, 4 and 0 are collinear
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 0, 2], [0, 1, 4], [1, 2, 2]])
    mesh = mesh_from_arrays(vertices, faces, frame=None)
    assert mesh.report.degenerate_faces_removed == 3
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3]])
    assert mesh.report.unreferenced_vertices_removed == 1  # vertex 4 only had a zero-area face


def test_duplicate_faces_removed_regardless_of_rotation_or_orientation():
    faces = np.array([[0, 1, 2], [1, 2, 0], [0, 2, 3], [2, 1, 0], [3, 2, 0]])
    mesh = mesh_from_arrays(SQUARE, faces, frame=None)
    assert mesh.report.duplicate_faces_removed == 3
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3]])


def test_unreferenced_vertices_removed_with_index_map():
    vertices = np.array([[9, 9, 9], [0, 0, 0], [5, 5, 5], [1, 0, 0], [0, 1, 0], [7, 7, 7]], np.float32)
    mesh = mesh_from_arrays(vertices, np.array([[1, 3, 4]]), frame=None)
    assert mesh.report.unreferenced_vertices_removed == 3
    np.testing.assert_array_equal(mesh.vertex_map, [1, 3, 4])
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2]])
    np.testing.assert_allclose(mesh.vertices, vertices[mesh.vertex_map])


def test_nonmanifold_edges_and_boundaries_are_kept_and_counted():
    vertices, faces = procedural.nonmanifold_fan(blades=3)
    mesh = mesh_from_arrays(vertices, faces, frame=None)
    np.testing.assert_array_equal(mesh.faces, faces)
    assert mesh.report.nonmanifold_edges == 1  # the spine, shared by three faces
    assert mesh.report.boundary_edges == 9
    assert "1 non-manifold edges" in "\n".join(mesh.report.lines())


def test_open_surface_and_higher_genus_accepted():
    vertices, faces = procedural.torus(rings=8, segments=6)
    mesh = mesh_from_arrays(vertices, faces[: len(faces) // 2])
    assert mesh.report.boundary_edges > 0 and len(mesh.faces) == len(faces) // 2


def test_nan_and_inf_vertices_rejected_with_count():
    vertices = SQUARE.copy()
    vertices[1, 0], vertices[3, 2] = np.nan, np.inf
    with pytest.raises(MeshError, match="2 vertices are NaN or infinite"):
        mesh_from_arrays(vertices, np.array([[0, 1, 2]]))


@pytest.mark.parametrize("faces,message", [
    ([[0, 1, 7]], "point past the 4 vertices"),
    ([[0, -1, 2]], "negative"),
    (np.zeros((0, 3)), "no faces"),
    ([[0, 0, 1], [2, 2, 2]], "non-zero area"),
])
def test_unrepairable_faces_raise(faces, message):
    with pytest.raises(MeshError, match=message):
        mesh_from_arrays(SQUARE, np.asarray(faces, np.int64))


def test_max_faces_limit_counts_triangles():
    vertices, faces = procedural.icosphere(1)
    with pytest.raises(MeshError, match="--max-faces 80"):
        mesh_from_arrays(vertices, faces, max_faces=79)
    assert len(mesh_from_arrays(vertices, faces, max_faces=80).faces) == 80


@pytest.mark.parametrize("vertices,faces", [
    (np.zeros((4, 2)), np.array([[0, 1, 2]])),
    (SQUARE, np.array([[0.0, 1.0, 2.0]])),
    (SQUARE, np.array([[0, 1]])),
    (np.array([["a", "b", "c"]]), np.array([[0, 0, 0]])),
])
def test_bad_array_shapes_and_dtypes_raise(vertices, faces):
    with pytest.raises(MeshError):
        mesh_from_arrays(vertices, faces)


def test_report_lines_name_every_step():
    text = "\n".join(mesh_from_arrays(SQUARE, np.array([[0, 1, 2, 3]])).report.lines())
    for word in ("triangulated", "degenerate", "duplicate", "unreferenced", "non-manifold", "boundary", "normals"):
        assert word in text
