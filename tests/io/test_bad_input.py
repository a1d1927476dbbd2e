import io
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.common import procedural
from tests.io import helpers
from text2mesh.errors import MeshError
from text2mesh.io import load_mesh

PNG = b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4
CUBE_V, CUBE_F = procedural.cube()
TRIANGLE_OBJ = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"

BAD_FILES = {
    "empty.obj": (b"", "is empty"),
    "blank.ply": (b"  \n\n ", "is empty"),
    "points.obj": (TRIANGLE_OBJ.encode(), "no faces"),
    "lines.obj": (TRIANGLE_OBJ.encode() + b"l 1 2 3\n", "no faces"),
    "points.ply": (b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
                   b"property float z\nend_header\n0 0 0\n1 1 1\n", "no faces"),
    "past.obj": (TRIANGLE_OBJ.encode() + b"f 1 2 9\n", "past the 3 vertices"),
    "past.off": (b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n", "past the 3 vertices"),
    "negative.off": (b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n", "negative"),
    "negative.ply": (helpers.polygon_ply_ascii([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, -2, 1]]).encode(), "negative"),
    "before_first.obj": (TRIANGLE_OBJ.encode() + b"f -5 -4 -3\n", "negative"),
    "zero_index.obj": (TRIANGLE_OBJ.encode() + b"f 0 1 2\n", "index 0"),
    "nan.obj": (b"v nan 0 0\nv 1 0 0\nv 0 1 0\nv inf 1 1\nf 1 2 3\n", "2 vertices are NaN"),
    "image.obj": (PNG, "no vertices"),
    "image.ply": (PNG, "not a PLY"),
    "image.stl": (PNG, "neither a binary STL"),
    "image.glb": (PNG, "not a glTF"),
    "image.off": (PNG, "not an OFF"),
    "image.fbx": (PNG, "Open3D could not read"),
    "text.gltf": (b"hello world", "not a glTF"),
    "bad_vertex.obj": (b"v 0 zero 0\n", "line 1 is not a valid vertex"),
    "truncated.off": (b"OFF\n8 12 0\n0 0 0\n", "truncated"),
    "truncated.ply": (helpers.polygon_ply_binary(helpers.POLYGON_VERTICES, helpers.POLYGONS)[:-7], "truncated"),
    "truncated.stl": (struct.pack("<80sI", b"binary", 5) + b"\0" * 60, "neither a binary STL"),
    "degenerate.obj": (b"v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "non-zero area"),
    "draco.gltf": (b'{"asset": {"version": "2.0"}, "extensionsRequired": ["KHR_draco_mesh_compression"]}',
                   "extensions"),
    "gltf1.gltf": (b'{"asset": {"version": "1.0"}}', "glTF 2.0"),
    "external.gltf": (b'{"asset": {"version": "2.0"}, "buffers": [{"uri": "gone.bin", "byteLength": 4}]}',
                      "missing"),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_bad_file_raises_one_line_naming_the_file(tmp_path, name):
    data, message = BAD_FILES[name]
    path = tmp_path / name
    path.write_bytes(data)
    with pytest.raises(MeshError, match=message) as error:
        load_mesh(path)
    text = str(error.value)
    assert "\n" not in text and str(path) in text and ";" in text  # problem; fix


def test_missing_file(tmp_path):
    with pytest.raises(MeshError, match="no such file"):
        load_mesh(tmp_path / "nope.obj")


def test_directory(tmp_path):
    with pytest.raises(MeshError, match="is a directory"):
        load_mesh(tmp_path)


@pytest.mark.parametrize("name", ["mesh.xyz", "mesh", "mesh.obj.bak"])
def test_unknown_extension(tmp_path, name):
    (tmp_path / name).write_text(TRIANGLE_OBJ + "f 1 2 3\n")
    with pytest.raises(MeshError, match="unknown mesh format") as raised:
        load_mesh(tmp_path / name)
    # an unknown format is converted, not renamed (a renamed .xyz point list is still no mesh)
    message = str(raised.value)
    assert "convert it to one of .obj, .ply" in message and "Blender or MeshLab" in message
    assert "rename" not in message and "\n" not in message
    assert len(load_mesh(tmp_path / name, file_type="obj").faces) == 1  # the explicit format fixes it


def test_stream_without_name_needs_a_format():
    with pytest.raises(MeshError, match="<stream>: unknown mesh format"):
        load_mesh(io.BytesIO(b"v 0 0 0"))


def test_over_max_faces_names_the_flag(tmp_path):
    helpers.write_with_open3d(tmp_path / "c.ply", CUBE_V, CUBE_F)
    with pytest.raises(MeshError, match="12 faces exceed the limit of 5; raise it with --max-faces 12"):
        load_mesh(tmp_path / "c.ply", max_faces=5)


def test_quads_over_max_faces_after_triangulation(tmp_path):
    (tmp_path / "q.obj").write_text(helpers.polygon_obj(helpers.POLYGON_VERTICES, helpers.POLYGONS))
    with pytest.raises(MeshError, match="6 triangles exceed the limit of 5"):
        load_mesh(tmp_path / "q.obj", max_faces=5)


@pytest.mark.parametrize("value", [0, -1, 2.5, True])
def test_invalid_max_faces(tmp_path, value):
    (tmp_path / "t.obj").write_text(TRIANGLE_OBJ + "f 1 2 3\n")
    with pytest.raises(MeshError, match="max_faces"):
        load_mesh(tmp_path / "t.obj", max_faces=value)


def test_not_a_path_or_file():
    with pytest.raises(MeshError, match="expected a path"):
        load_mesh(42)


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=300), st.sampled_from([".obj", ".ply", ".off", ".stl", ".glb", ".gltf"]))
def test_random_bytes_never_crash_the_readers(data, ext):
    try:
        mesh = load_mesh(io.BytesIO(data), ext)
    except MeshError as error:
        assert "\n" not in str(error)
    else:
        assert np.isfinite(mesh.normals).all()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-10, 10)), min_size=1, max_size=8),
       st.lists(st.lists(st.integers(-9, 9), min_size=1, max_size=5), max_size=8))
def test_random_obj_soups_load_or_raise_mesh_error(points, polygons):
    text = "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in points)
    text += "".join("f " + " ".join(str(i) for i in p) + "\n" for p in polygons)
    try:
        mesh = load_mesh(io.BytesIO(text.encode()), "obj")
    except MeshError as error:
        assert "\n" not in str(error)
    else:
        assert np.isfinite(mesh.vertices).all() and np.isfinite(mesh.normals).all()
