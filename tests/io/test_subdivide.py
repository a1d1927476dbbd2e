import numpy as np
import pytest

from tests.common import procedural
from text2mesh.errors import MeshError
from text2mesh.io import Mesh, mesh_from_arrays, mesh_statistics, subdivide_barycentric, subdivide_to_edge_length
from text2mesh.io.repair import unique_edges


@pytest.fixture
def cube():
    vertices, faces = procedural.cube()
    colors = np.linspace(0, 1, 24, dtype=np.float32).reshape(8, 3)
    return mesh_from_arrays(vertices, faces, colors=colors)


def _area(mesh):
    return mesh_statistics(mesh).surface_area


def test_barycentric_adds_a_degree_three_centroid_per_face(cube):
    result = subdivide_barycentric(cube)
    assert isinstance(result, Mesh)
    assert result.vertices.shape == (8 + 12, 3) and result.faces.shape == (36, 3)
    assert result.normals.shape == result.vertices.shape and result.colors.shape == result.vertices.shape
    np.testing.assert_array_equal(result.vertices[:8], cube.vertices)
    np.testing.assert_allclose(result.vertices[8:], cube.vertices[cube.faces].mean(1), atol=1e-7)
    np.testing.assert_allclose(result.colors[8:], cube.colors[cube.faces].mean(1), atol=1e-7)
    degree = np.bincount(unique_edges(result.faces)[0].reshape(-1), minlength=len(result.vertices))
    assert (degree[8:] == 3).all()
    np.testing.assert_array_equal(result.vertex_map, list(range(8)) + [-1] * 12)
    assert np.isclose(_area(result), _area(cube), rtol=1e-6)
    assert mesh_statistics(result).boundary_edges == 0
    assert "barycentric" in result.report.lines()[-1]


def test_barycentric_iterations_multiply_faces(cube):
    assert len(subdivide_barycentric(cube, iterations=2).faces) == 12 * 9


def test_barycentric_keeps_orientation(cube):
    result = subdivide_barycentric(cube)
    v = result.vertices
    face_normals = np.cross(v[result.faces[:, 1]] - v[result.faces[:, 0]], v[result.faces[:, 2]] - v[result.faces[:, 0]])
    outward = np.einsum("ij,ij->i", face_normals, v[result.faces].mean(1))
    assert (outward > 0).all()


@pytest.mark.parametrize("target", [0.9, 0.3, 0.07])
def test_edge_length_target_is_met_without_cracks(cube, target):
    result = subdivide_to_edge_length(cube, target)
    edges, counts, _ = unique_edges(result.faces)
    lengths = np.linalg.norm(result.vertices[edges[:, 0]] - result.vertices[edges[:, 1]], axis=1)
    assert lengths.max() <= target
    assert (counts == 2).all()  # closed stays closed: every midpoint is shared by both faces of its edge
    np.testing.assert_array_equal(result.vertices[:8], cube.vertices)
    assert np.isclose(_area(result), _area(cube), rtol=1e-5)
    assert mesh_statistics(result).euler_characteristic == 2
    assert np.isfinite(result.normals).all()


def test_edge_length_shares_midpoints_across_nonmanifold_edges():
    vertices, faces = procedural.nonmanifold_fan(blades=3)
    mesh = mesh_from_arrays(vertices, faces)
    result = subdivide_to_edge_length(mesh, 0.2)
    stats = mesh_statistics(result)
    assert stats.components == 1 and stats.nonmanifold_edges > 0
    # the spine (original vertices 0 and 1) is split into pieces each shared by all three blades
    a, b = result.vertices[0], result.vertices[1]
    off_line = np.linalg.norm(np.cross(result.vertices - a, b - a), axis=1)
    spine = np.flatnonzero(off_line < 1e-6)
    edges, counts, _ = unique_edges(result.faces)
    on_spine = np.isin(edges, spine).all(1)
    assert on_spine.sum() >= 5 and (counts[on_spine] == 3).all()


def test_edge_length_leaves_short_meshes_alone(cube):
    result = subdivide_to_edge_length(cube, 10.0)
    np.testing.assert_array_equal(result.faces, cube.faces)


def test_edge_length_interpolates_colours(cube):
    result = subdivide_to_edge_length(cube, 0.6)
    assert result.colors.shape == (len(result.vertices), 3)
    assert result.colors.min() >= cube.colors.min() and result.colors.max() <= cube.colors.max()


def test_edge_length_face_limit(cube):
    with pytest.raises(MeshError, match="raise --max-faces"):
        subdivide_to_edge_length(cube, 0.01, max_faces=1000)


@pytest.mark.parametrize("length", [0, -1.0, float("nan"), float("inf"), "0.1"])
def test_edge_length_bad_target(cube, length):
    with pytest.raises(MeshError, match="max_edge_length"):
        subdivide_to_edge_length(cube, length)


@pytest.mark.parametrize("iterations", [0, -2, 1.5])
def test_barycentric_bad_iterations(cube, iterations):
    with pytest.raises(MeshError, match="iterations"):
        subdivide_barycentric(cube, iterations)


def test_subdivision_needs_a_mesh():
    with pytest.raises(MeshError, match="expected a Mesh"):
        subdivide_barycentric(procedural.cube())
    with pytest.raises(MeshError, match="expected a Mesh"):
        subdivide_to_edge_length(procedural.cube(), 0.1)
