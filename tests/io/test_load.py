import io
import json

import numpy as np
import pytest
import trimesh

from tests.common import procedural
from tests.io import helpers
from text2mesh.io import Mesh, load_mesh
from text2mesh.io.colors import linear_to_srgb
from text2mesh.io.formats import READABLE


@pytest.fixture
def torus():
    return procedural.torus(rings=12, segments=8)


@pytest.mark.parametrize("ext,ascii", [(".ply", False), (".ply", True), (".obj", True), (".off", True),
                                       (".glb", False), (".gltf", True)])
def test_reads_open3d_files_in_file_order(tmp_path, torus, ext, ascii):
    vertices, faces = torus
    path = tmp_path / f"torus{ext}"
    helpers.write_with_open3d(path, vertices, faces, ascii=ascii)
    mesh = load_mesh(path, frame=None)
    assert isinstance(mesh, Mesh)
    assert mesh.vertices.dtype == np.float32 and mesh.vertices.shape == vertices.shape
    assert mesh.faces.dtype == np.int64 and mesh.faces.shape == faces.shape
    np.testing.assert_allclose(mesh.vertices, vertices, atol=1e-6)
    np.testing.assert_array_equal(mesh.faces, faces)
    np.testing.assert_array_equal(mesh.vertex_map, np.arange(len(vertices)))


@pytest.mark.parametrize("ext", [".ply", ".obj", ".off"])
def test_reads_vertex_colours_written_by_open3d(tmp_path, torus, ext):
    vertices, faces = torus
    colors = np.random.default_rng(0).integers(0, 256, (len(vertices), 3)) / 255.0
    helpers.write_with_open3d(tmp_path / f"c{ext}", vertices, faces, colors, ascii=True)
    mesh = load_mesh(tmp_path / f"c{ext}")
    np.testing.assert_allclose(mesh.colors, colors, atol=1e-6 if ext == ".obj" else 1 / 255)


def test_glb_colours_are_linear_light_and_read_as_srgb(tmp_path, torus):
    vertices, faces = torus
    linear = np.random.default_rng(1).random((len(vertices), 3))
    helpers.write_with_open3d(tmp_path / "c.glb", vertices, faces, linear)
    mesh = load_mesh(tmp_path / "c.glb")
    np.testing.assert_allclose(mesh.colors, linear_to_srgb(linear), atol=1e-5)


def test_binary_stl_merges_identical_corners_in_first_seen_order(tmp_path, torus):
    vertices, faces = torus
    helpers.write_with_open3d(tmp_path / "t.stl", vertices, faces)
    mesh = load_mesh(tmp_path / "t.stl", frame=None)
    assert mesh.vertices.shape == vertices.shape and mesh.faces.shape == faces.shape
    # same triangles, as positions
    np.testing.assert_allclose(mesh.vertices[mesh.faces], vertices[faces], atol=1e-6)
    assert any("STL" in note for note in mesh.report.notes)


def test_ascii_stl(tmp_path):
    vertices, faces = procedural.cube()
    (tmp_path / "c.stl").write_text(helpers.ascii_stl(vertices, faces))
    mesh = load_mesh(tmp_path / "c.stl", frame=None)
    assert len(mesh.vertices) == 8 and len(mesh.faces) == 12
    np.testing.assert_allclose(mesh.vertices[mesh.faces], vertices[faces], atol=1e-7)
    assert mesh.report.boundary_edges == 0


@pytest.mark.parametrize("make,name", [
    (lambda v, p: helpers.polygon_obj(v, p).encode(), "p.obj"),
    (lambda v, p: helpers.polygon_off(v, p).encode(), "p.off"),
    (lambda v, p: helpers.polygon_ply_ascii(v, p).encode(), "p.ply"),
    (lambda v, p: helpers.polygon_ply_binary(v, p), "p.ply"),
    (lambda v, p: helpers.polygon_ply_binary(v, p, big_endian=True), "p.ply"),
    (lambda v, p: helpers.polygon_ply_binary(v, p, extras=True), "p.ply"),
])
def test_polygons_are_fan_triangulated_and_counted(tmp_path, make, name):
    (tmp_path / name).write_bytes(make(helpers.POLYGON_VERTICES, helpers.POLYGONS))
    mesh = load_mesh(tmp_path / name, frame=None)
    assert mesh.report.file_faces == 3 and mesh.report.polygons_triangulated == 2
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3], [1, 4, 5], [4, 7, 5], [4, 5, 6], [4, 6, 2]])
    np.testing.assert_allclose(mesh.vertices, helpers.POLYGON_VERTICES)


def test_obj_relative_indices_and_texture_slashes():
    text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\nf -3/1/1 -2/1/1 -1/1/1\nv 1 1 0\nf 2//1 4//1 3//1\n"
    mesh = load_mesh(io.BytesIO(text.encode()), "obj", frame=None)
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [1, 3, 2]])


def test_stream_with_name_and_text_stream():
    vertices, faces = procedural.cube()
    text = helpers.polygon_obj(vertices, faces)
    assert len(load_mesh(io.StringIO(text), ".OBJ").faces) == 12
    stream = io.BytesIO(text.encode())
    stream.name = "cube.obj"
    assert len(load_mesh(stream).faces) == 12


def _two_node_gltf(tmp_path):
    """A scene with one triangle mesh used by two nodes (TRS and matrix) plus a line primitive."""
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    indices = np.array([0, 1, 2], np.uint16)
    blob = positions.tobytes() + indices.tobytes() + b"\0\0"
    document = {
        "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 1]}],
        "nodes": [{"mesh": 0, "translation": [0, 0, 5], "rotation": [0, 0, 0.7071067811865476, 0.7071067811865476],
                   "scale": [2, 2, 2]},
                  {"matrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 10, 0, 0, 1], "children": [2]},
                  {"mesh": 1, "scale": [-1, 1, 1]}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]},
                   {"primitives": [{"attributes": {"POSITION": 0}, "indices": 1},
                                   {"attributes": {"POSITION": 0}, "mode": 1}]}],
        "buffers": [{"byteLength": len(blob), "uri": "data.bin"}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 36}, {"buffer": 0, "byteOffset": 36, "byteLength": 6}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                       "min": [0, 0, 0], "max": [1, 1, 0]},
                      {"bufferView": 1, "componentType": 5123, "count": 3, "type": "SCALAR"}],
    }
    (tmp_path / "data.bin").write_bytes(blob)
    (tmp_path / "scene.gltf").write_text(json.dumps(document))
    return tmp_path / "scene.gltf"


def test_gltf_scene_merges_nodes_with_their_transforms(tmp_path):
    path = _two_node_gltf(tmp_path)
    mesh = load_mesh(path, frame=None)
    assert len(mesh.faces) == 2 and len(mesh.vertices) == 6
    assert any("line" in note for note in mesh.report.notes)
    # oracle: trimesh's own scene graph, flattened
    scene = trimesh.load(path, process=False, force="scene")
    expected = np.concatenate([scene.geometry[g].vertices @ t[:3, :3].T + t[:3, 3]
                               for n in scene.graph.nodes_geometry for t, g in [scene.graph[n]]
                               if len(getattr(scene.geometry[g], "faces", []))])
    assert sorted(map(tuple, np.round(mesh.vertices, 5))) == sorted(map(tuple, np.round(expected, 5)))
    np.testing.assert_allclose(mesh.vertices[:3], [[0, 0, 5], [0, 2, 5], [-2, 0, 5]], atol=1e-6)
    np.testing.assert_allclose(mesh.vertices[3:], [[10, 0, 0], [9, 0, 0], [10, 1, 0]], atol=1e-6)
    # the mirrored instance keeps facing the same way as the unmirrored ones
    normals = np.cross(*(mesh.vertices[mesh.faces[:, [1, 2]]] - mesh.vertices[mesh.faces[:, [0]]]).transpose(1, 0, 2))
    assert np.all(normals[:, 2] > 0)


def test_registry_has_every_issue_format():
    assert set(READABLE) >= {".obj", ".ply", ".off", ".stl", ".glb", ".gltf", ".fbx"}


def test_fbx_through_open3d_merges_assimp_corners(tmp_path):
    vertices, faces = procedural.cube()
    (tmp_path / "cube.fbx").write_text(helpers.ascii_fbx(vertices, faces))
    mesh = load_mesh(tmp_path / "cube.fbx", frame=None)
    assert len(mesh.vertices) == 8 and len(mesh.faces) == 12
    assert sorted(map(tuple, mesh.vertices[mesh.faces].reshape(-1, 9).round(6))) == sorted(
        map(tuple, vertices[faces].reshape(-1, 9).round(6)))
    assert mesh.report.boundary_edges == 0 and any("Open3D" in note for note in mesh.report.notes)


def test_fbx_non_triangle_polygons_are_reported(tmp_path):
    (tmp_path / "q.fbx").write_text(helpers.ascii_fbx(helpers.POLYGON_VERTICES, helpers.POLYGONS))
    mesh = load_mesh(tmp_path / "q.fbx", frame=None)
    assert len(mesh.faces) == 1 and any("non-triangle" in note for note in mesh.report.notes)


@pytest.mark.parametrize("extras", [False, True])
def test_binary_ply_triangles_take_the_fixed_row_path(tmp_path, extras):
    vertices, faces = procedural.icosphere(1)
    (tmp_path / "t.ply").write_bytes(helpers.polygon_ply_binary(vertices, faces, big_endian=True, extras=extras))
    mesh = load_mesh(tmp_path / "t.ply", frame=None)
    np.testing.assert_array_equal(mesh.faces, faces)
    np.testing.assert_allclose(mesh.vertices, vertices)


@pytest.mark.parametrize("ext", [".glb", ".ply", ".obj"])
def test_texture_coordinates_written_by_trimesh_are_reported_as_not_kept(tmp_path, torus, ext):
    from PIL import Image

    from text2mesh.io.repair import TEXTURE_COORDINATES_DROPPED

    vertices, faces = torus
    textured = trimesh.Trimesh(vertices, faces, process=False)
    uv = np.random.default_rng(0).random((len(vertices), 2))
    textured.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.new("RGB", (4, 4)))
    path = tmp_path / f"textured{ext}"
    textured.export(path)
    assert load_mesh(path).report.texture_coordinates_dropped
    assert TEXTURE_COORDINATES_DROPPED in load_mesh(path).report.lines()
    plain = tmp_path / f"plain{ext}"
    trimesh.Trimesh(vertices, faces, process=False).export(plain)
    assert not load_mesh(plain).report.texture_coordinates_dropped
