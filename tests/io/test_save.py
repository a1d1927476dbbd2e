import dataclasses
import json
import os
import struct

import numpy as np
import open3d as o3d
import pytest
import torch
import trimesh

from tests.common import procedural
from text2mesh.errors import MeshError
from text2mesh.io import load_mesh, mesh_from_arrays, save_mesh
from text2mesh.io.formats import FORMATS, WRITABLE


@pytest.fixture
def mesh():
    vertices, faces = procedural.torus(rings=12, segments=8)
    return mesh_from_arrays(vertices * 3 + np.float32([1, 2, -4]), faces)


def _colors(count, seed=0):
    # multiples of 1/255 survive the uint8 quantisation of PLY exactly
    return np.random.default_rng(seed).integers(0, 256, (count, 3)).astype(np.float32) / 255


def test_writable_formats():
    assert set(WRITABLE) == {".ply", ".obj", ".glb"}
    assert all(FORMATS[ext].write is not None for ext in WRITABLE)


@pytest.mark.parametrize("ext", WRITABLE)
@pytest.mark.parametrize("with_colors", [True, False])
def test_round_trip_keeps_vertices_faces_colours_in_order(tmp_path, mesh, ext, with_colors):
    colors = _colors(len(mesh.vertices)) if with_colors else None
    path = tmp_path / f"out{ext}"
    save_mesh(mesh, path, colors)
    again = load_mesh(path)
    np.testing.assert_allclose(again.vertices, mesh.vertices, atol=1e-6)
    np.testing.assert_array_equal(again.faces, mesh.faces)
    np.testing.assert_array_equal(again.vertex_map, np.arange(len(mesh.vertices)))
    np.testing.assert_allclose(again.normalization.center, mesh.normalization.center, atol=1e-5)
    np.testing.assert_allclose(again.normalization.scale, mesh.normalization.scale, rtol=1e-6)
    if with_colors:
        np.testing.assert_allclose(again.colors, colors, atol=1e-6)
    else:
        assert again.colors is None


@pytest.mark.parametrize("ext", WRITABLE)
def test_export_returns_to_the_input_frame_unless_normalized(tmp_path, mesh, ext):
    save_mesh(mesh, tmp_path / f"a{ext}")
    save_mesh(mesh, tmp_path / f"b{ext}", normalized=True)
    original = load_mesh(tmp_path / f"a{ext}", frame=None).vertices
    normalized = load_mesh(tmp_path / f"b{ext}", frame=None).vertices
    np.testing.assert_allclose(original, mesh.normalization.to_original(mesh.vertices), atol=1e-5)
    np.testing.assert_allclose(normalized, mesh.vertices, atol=1e-6)


def test_displaced_torch_vertices_and_colours(tmp_path, mesh):
    displaced = torch.from_numpy(mesh.vertices + 0.01 * mesh.normals).requires_grad_()
    colors = torch.full((len(mesh.vertices), 3), 0.5, requires_grad=True)
    save_mesh(dataclasses.replace(mesh, vertices=displaced * 1), tmp_path / "d.ply", colors * 1)
    again = load_mesh(tmp_path / "d.ply", frame=None)
    np.testing.assert_allclose(again.vertices, mesh.normalization.to_original(displaced.detach().numpy()), atol=1e-5)
    np.testing.assert_allclose(again.colors, 128 / 255, atol=1e-6)


def test_uint8_colours_accepted(tmp_path, mesh):
    colors = np.random.default_rng(3).integers(0, 256, (len(mesh.vertices), 3)).astype(np.uint8)
    save_mesh(mesh, tmp_path / "u.obj", colors)
    np.testing.assert_allclose(load_mesh(tmp_path / "u.obj").colors, colors / 255, atol=1e-6)


def test_obj_vertex_lines_carry_rgb(tmp_path, mesh):
    save_mesh(mesh, tmp_path / "c.obj", _colors(len(mesh.vertices)))
    lines = [line.split() for line in (tmp_path / "c.obj").read_text().splitlines() if line.startswith("v ")]
    assert len(lines) == len(mesh.vertices) and all(len(parts) == 7 for parts in lines)


def test_ply_is_binary_with_uchar_colours_and_open3d_reads_it(tmp_path, mesh):
    colors = _colors(len(mesh.vertices))
    save_mesh(mesh, tmp_path / "c.ply", colors)
    data = (tmp_path / "c.ply").read_bytes()
    assert b"format binary_little_endian" in data[:200] and b"property uchar red" in data[:400]
    read = o3d.io.read_triangle_mesh(str(tmp_path / "c.ply"))
    np.testing.assert_allclose(np.asarray(read.vertex_colors), colors, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(read.triangles), mesh.faces)


def test_glb_is_valid_for_other_viewers(tmp_path, mesh):
    colors = _colors(len(mesh.vertices))
    save_mesh(mesh, tmp_path / "c.glb", colors)
    data = (tmp_path / "c.glb").read_bytes()
    magic, version, length = struct.unpack_from("<4sII", data)
    assert (magic, version, length) == (b"glTF", 2, len(data)) and length % 4 == 0
    json_length = struct.unpack_from("<I", data, 12)[0]
    document = json.loads(data[20:20 + json_length])
    attributes = document["meshes"][0]["primitives"][0]["attributes"]
    assert {"POSITION", "NORMAL", "COLOR_0"} <= set(attributes)
    position = document["accessors"][attributes["POSITION"]]
    original = mesh.normalization.to_original(mesh.vertices)
    np.testing.assert_allclose(position["min"], original.min(0), atol=1e-5)
    # independent readers: trimesh and Open3D see the same geometry
    scene = trimesh.load(tmp_path / "c.glb", process=False, force="scene")
    (geometry,) = scene.geometry.values()
    np.testing.assert_allclose(geometry.vertices, original, atol=1e-5)
    np.testing.assert_array_equal(geometry.faces, mesh.faces)
    read = o3d.io.read_triangle_mesh(str(tmp_path / "c.glb"))  # Open3D reorders vertices: compare as sets
    assert len(read.triangles) == len(mesh.faces)
    np.testing.assert_allclose(np.unique(np.asarray(read.vertices).round(4), axis=0),
                               np.unique(original.round(4), axis=0), atol=1e-4)


def _leftovers(directory):
    return sorted(p.name for p in directory.iterdir())


@pytest.mark.parametrize("make_bad,message", [
    (lambda m: (m, "out.xyz", None), "cannot write"),
    (lambda m: (m, "out.ply", np.ones((3, 3))), "colors must have shape"),
    (lambda m: (m, "out.ply", np.full((len(m.vertices), 3), 2.0)), r"\[0, 1\]"),
    (lambda m: (m, "out.ply", np.full((len(m.vertices), 3), np.nan)), "NaN"),
    (lambda m: (dataclasses.replace(m, vertices=m.vertices * np.nan), "out.glb", None), "NaN"),
    (lambda m: (dataclasses.replace(m, faces=m.faces + 10**6), "out.obj", None), "indices"),
    (lambda m: ("not a mesh", "out.ply", None), "needs a Mesh"),
])
def test_bad_save_raises_and_writes_nothing(tmp_path, mesh, make_bad, message):
    value, name, colors = make_bad(mesh)
    with pytest.raises(MeshError, match=message):
        save_mesh(value, tmp_path / name, colors)
    assert _leftovers(tmp_path) == []


def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path, mesh, monkeypatch):
    target = tmp_path / "keep.ply"
    target.write_bytes(b"old")

    def broken_replace(source, destination):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(MeshError, match="No space left"):
        save_mesh(mesh, target)
    assert target.read_bytes() == b"old" and _leftovers(tmp_path) == ["keep.ply"]


def test_save_creates_missing_directories(tmp_path, mesh):
    save_mesh(mesh, tmp_path / "a" / "b" / "m.glb")
    assert len(load_mesh(tmp_path / "a" / "b" / "m.glb").faces) == len(mesh.faces)


@pytest.mark.parametrize("umask", [0o022, 0o077])
def test_saved_files_get_the_usual_permissions(tmp_path, mesh, umask):
    previous = os.umask(umask)
    try:
        for ext in WRITABLE:
            save_mesh(mesh, tmp_path / f"out{ext}")
    finally:
        os.umask(previous)
    for ext in WRITABLE:
        assert (tmp_path / f"out{ext}").stat().st_mode & 0o777 == 0o666 & ~umask
