import dataclasses

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tests.common import procedural
from text2mesh.errors import MeshError
from text2mesh.io import Mesh, Normalization, mesh_from_arrays, reframe, vertex_normals


def test_normalization_into_unit_box_and_back():
    vertices, faces = procedural.torus()
    moved = vertices * np.array([4.0, 2.0, 1.0], np.float32) + np.array([10, -3, 7], np.float32)
    mesh = mesh_from_arrays(moved, faces)
    low, high = mesh.vertices.min(0), mesh.vertices.max(0)
    np.testing.assert_allclose(low + high, 0, atol=1e-6)
    assert np.isclose((high - low).max(), 1.0, atol=1e-6)
    assert isinstance(mesh.normalization, Normalization)
    np.testing.assert_allclose(mesh.normalization.to_original(mesh.vertices), moved, atol=1e-5)
    np.testing.assert_allclose(mesh.normalization.to_normalized(moved), mesh.vertices, atol=1e-6)


def test_unnormalized_keeps_coordinates_and_identity_transform():
    vertices, faces = procedural.cube()
    mesh = mesh_from_arrays(vertices * 7, faces, frame=None)
    np.testing.assert_allclose(mesh.vertices, vertices * 7)
    assert mesh.normalization.scale == 1.0 and not mesh.normalization.center.any()


def test_mesh_dtypes_and_shapes():
    vertices, faces = procedural.uv_sphere(8, 16)
    mesh = mesh_from_arrays(torch.from_numpy(vertices).double(), torch.from_numpy(faces).int())
    assert isinstance(mesh, Mesh)
    assert mesh.vertices.dtype == np.float32 and mesh.vertices.shape == vertices.shape
    assert mesh.faces.dtype == np.int64 and mesh.faces.shape == faces.shape
    assert mesh.normals.dtype == np.float32 and mesh.normals.shape == vertices.shape
    assert mesh.vertex_map.dtype == np.int64 and mesh.colors is None
    assert dataclasses.replace(mesh, vertices=mesh.vertices + 0).faces is mesh.faces


def test_sphere_normals_point_outward_radially():
    vertices, faces = procedural.icosphere(3)
    normals = vertex_normals(vertices, faces)
    radial = vertices / np.linalg.norm(vertices, axis=1, keepdims=True)
    assert np.einsum("ij,ij->i", normals, radial).min() > 0.999
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1, atol=1e-6)


def test_normals_are_area_weighted():
    # vertex 0 joins a big face in the xy plane and a small face in the xz plane
    vertices = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [0, 0, -1], [1, 0, 0]], np.float32)
    faces = np.array([[0, 1, 2], [0, 3, 4]])
    normal = vertex_normals(vertices, faces)[0]
    expected = 2.0 * np.array([0, 0, 1]) + 0.5 * np.array([0, -1, 0])  # area times unit normal
    np.testing.assert_allclose(normal, expected / np.linalg.norm(expected), atol=1e-6)


def test_cancelling_and_isolated_vertices_get_finite_fallbacks():
    # two opposite faces over the same corners cancel exactly; vertex 3 has no face at all
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5], [0, 0, 0]], np.float32)
    faces = np.array([[0, 1, 2], [0, 2, 1], [4, 4, 4]])
    normals = vertex_normals(vertices, faces)
    assert np.isfinite(normals).all()
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1, atol=1e-6)


def test_fan_normals_fall_back_and_are_counted():
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], np.float32)
    # two faces touching only at vertex 0 (no shared edge: winding repair leaves each as it is) with
    # opposite normals of equal area
    faces = np.array([[0, 1, 2], [0, 4, 3]])
    mesh = mesh_from_arrays(vertices, faces, frame=None)
    assert mesh.report.faces_rewound == 0
    assert mesh.report.normal_fallbacks >= 1
    assert np.isfinite(mesh.normals).all()


@pytest.mark.parametrize("vertices,faces", [
    (np.zeros((3, 2)), np.array([[0, 1, 2]])),
    (np.zeros((3, 3)), np.array([[0, 1, 3]])),
    (np.zeros((3, 3)), np.array([[0.0, 1.0, 2.0]])),
    (np.full((3, 3), np.nan), np.array([[0, 1, 2]])),
])
def test_vertex_normals_bad_input(vertices, faces):
    with pytest.raises(MeshError):
        vertex_normals(vertices, faces)


soups = st.integers(1, 12).flatmap(lambda n: st.tuples(
    hnp.arrays(np.float64, (n, 3), elements=st.sampled_from([0.0, 1.0, -1.0, 0.5, 1e-9, 1e6, 3.0, 1e300, -1e-300])),
    hnp.arrays(np.int64, st.tuples(st.integers(0, 16), st.sampled_from([3, 4])), elements=st.integers(0, n - 1))))


@settings(max_examples=150, deadline=None)
@given(soups, st.sampled_from([None, "box", "sphere"]))
def test_random_triangle_soups_never_crash_or_yield_nan(soup, frame):
    vertices, faces = soup
    try:
        mesh = mesh_from_arrays(vertices, faces, frame=frame)
    except MeshError as error:
        assert "\n" not in str(error)
        return
    assert np.isfinite(mesh.vertices).all() and np.isfinite(mesh.normals).all()
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1, atol=1e-5)
    assert len(mesh.faces) >= 1 and mesh.faces.max() < len(mesh.vertices)
    np.testing.assert_array_equal(np.unique(mesh.faces), np.arange(len(mesh.vertices)))
    if frame == "box":
        assert np.abs(mesh.vertices).max() <= 0.5 + 1e-6
    elif frame == "sphere":
        assert np.linalg.norm(mesh.vertices, axis=1).max() <= 1 + 1e-6


@pytest.mark.parametrize("scale", [1e-200, 1e200])
def test_normals_of_extreme_scales(scale):
    vertices, faces = procedural.icosphere(1)
    expected = vertex_normals(vertices, faces)
    np.testing.assert_allclose(vertex_normals(vertices.astype(np.float64) * scale, faces), expected, atol=1e-6)
    mesh = mesh_from_arrays(vertices.astype(np.float64) * scale, faces)
    assert len(mesh.faces) == len(faces) and np.isfinite(mesh.normals).all()
    np.testing.assert_allclose(mesh.normalization.to_original(mesh.vertices), vertices.astype(np.float64) * scale,
                               rtol=1e-5, atol=1e-7 * scale)


def test_unnormalized_coordinates_beyond_float32_raise():
    vertices, faces = procedural.cube()
    with pytest.raises(MeshError, match="float32"):
        mesh_from_arrays(vertices.astype(np.float64) * 1e300, faces, frame=None)


@pytest.mark.parametrize("loaded_in", [None, "box", "sphere"])
def test_the_sphere_frame_is_about_the_centroid_and_maps_back(loaded_in):
    vertices, faces = procedural.torus(rings=16, segments=8)
    file_vertices = vertices * np.float32([3, 1, 2]) + np.float32([5, -2, 1])
    mesh = mesh_from_arrays(file_vertices, faces, frame=loaded_in)
    framed = reframe(mesh, "sphere")
    direct = mesh_from_arrays(file_vertices, faces, frame="sphere")  # normalized once, from the file's frame
    np.testing.assert_allclose(framed.vertices, direct.vertices, atol=1e-6)
    np.testing.assert_allclose(framed.normalization.center, direct.normalization.center, atol=1e-6)
    radii = np.linalg.norm(framed.vertices, axis=1)
    assert radii.max() == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(framed.vertices.mean(0), 0, atol=1e-6)
    np.testing.assert_allclose(framed.normalization.to_original(framed.vertices), file_vertices, atol=2e-5)
    np.testing.assert_array_equal(framed.faces, mesh.faces)
    np.testing.assert_array_equal(framed.normals, mesh.normals)  # a uniform scaling keeps directions
    np.testing.assert_array_equal(framed.vertex_map, mesh.vertex_map)
    again = reframe(framed, "sphere")
    np.testing.assert_allclose(again.vertices, framed.vertices, atol=1e-6)
