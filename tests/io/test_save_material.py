"""A ``--material pbr`` mesh saved by save_mesh, read back by our reader, trimesh, Open3D and the glTF validator."""

import dataclasses
import json
import struct

import numpy as np
import open3d as o3d
import pytest
import torch
import trimesh

from tests.common import procedural
from tests.gltf import validate_gltf
from text2mesh.errors import MeshError
from text2mesh.io import load_mesh, mesh_from_arrays, save_mesh
from text2mesh.io.ply import read_vertex_properties


@pytest.fixture
def mesh():
    vertices, faces = procedural.torus(rings=12, segments=8)
    return mesh_from_arrays(vertices * 3 + np.float32([1, 2, -4]), faces)


def _material(count: int):
    """Roughness a ramp over the vertices, metallic its mirror squared: values no 8-bit quantisation keeps."""
    roughness = np.linspace(0.013, 0.987, count).astype(np.float32)
    return roughness, ((1 - roughness) ** 2).astype(np.float32)


def _glb_json(path) -> dict:
    data = path.read_bytes()
    (length,) = struct.unpack_from("<I", data, 12)
    return json.loads(data[20:20 + length])


def test_the_ply_keeps_roughness_and_metallic_as_exact_float_vertex_properties(tmp_path, mesh):
    roughness, metallic = _material(len(mesh.vertices))
    colors = np.random.default_rng(1).integers(0, 256, (len(mesh.vertices), 3)).astype(np.float32) / 255
    path = tmp_path / "mesh.ply"
    save_mesh(mesh, path, colors, roughness=roughness, metallic=metallic)
    header = path.read_bytes().split(b"end_header")[0].decode().splitlines()
    after_colours = header[header.index("property uchar blue") + 1:]
    assert after_colours[:2] == ["property float roughness", "property float metallic"]
    ours = read_vertex_properties(path.read_bytes(), str(path), ("roughness", "metallic", "gloss"))
    assert set(ours) == {"roughness", "metallic"}
    np.testing.assert_array_equal(ours["roughness"], roughness)  # float32 in, float32 out: exact
    np.testing.assert_array_equal(ours["metallic"], metallic)
    raw = trimesh.load(path, process=False).metadata["_ply_raw"]["vertex"]["data"]
    np.testing.assert_array_equal(raw["roughness"].reshape(-1), roughness)
    np.testing.assert_array_equal(raw["metallic"].reshape(-1), metallic)
    cloud = o3d.t.io.read_point_cloud(str(path))  # Open3D's tensor reader keeps unknown float properties
    np.testing.assert_array_equal(cloud.point.roughness.numpy().reshape(-1), roughness)
    np.testing.assert_array_equal(cloud.point.metallic.numpy().reshape(-1), metallic)
    # the mesh itself reads back as before: the extra properties are no colours and no labels
    again = load_mesh(path)
    np.testing.assert_allclose(again.vertices, mesh.vertices, atol=1e-6)
    np.testing.assert_allclose(again.colors, colors, atol=1e-6)
    assert set(again.parts) == set(mesh.parts)


def test_the_glb_material_carries_the_mean_roughness_and_metallic_and_keeps_the_vertex_colours(tmp_path, mesh):
    roughness, metallic = _material(len(mesh.vertices))
    colors = np.random.default_rng(2).random((len(mesh.vertices), 3)).astype(np.float32)
    path = tmp_path / "mesh.glb"
    save_mesh(mesh, path, torch.from_numpy(colors), roughness=torch.from_numpy(roughness),
              metallic=torch.from_numpy(metallic))
    document = _glb_json(path)
    (material,) = document["materials"]
    pbr = material["pbrMetallicRoughness"]
    assert pbr["roughnessFactor"] == pytest.approx(float(np.mean(roughness.astype(np.float64))), abs=1e-9)
    assert pbr["metallicFactor"] == pytest.approx(float(np.mean(metallic.astype(np.float64))), abs=1e-9)
    assert 0.3 < pbr["metallicFactor"] < 0.4 and pbr["baseColorFactor"] == [1, 1, 1, 1] and material["doubleSided"]
    assert "COLOR_0" in document["meshes"][0]["primitives"][0]["attributes"]
    loaded = trimesh.load(path, force="mesh", process=False)
    assert loaded.visual.material.roughnessFactor == pytest.approx(pbr["roughnessFactor"])
    assert loaded.visual.material.metallicFactor == pytest.approx(pbr["metallicFactor"])
    np.testing.assert_allclose(load_mesh(path).colors, colors, atol=1e-5)  # COLOR_0 as without a material
    (report,) = validate_gltf(path)
    assert report["errors"] == 0 and report["warnings"] == 0, report["messages"]


def test_the_obj_is_the_diffuse_obj_whatever_the_material(tmp_path, mesh):
    roughness, metallic = _material(len(mesh.vertices))
    colors = np.random.default_rng(3).random((len(mesh.vertices), 3)).astype(np.float32)
    save_mesh(mesh, tmp_path / "plain.obj", colors)
    save_mesh(mesh, tmp_path / "pbr.obj", colors, roughness=roughness, metallic=metallic)
    assert (tmp_path / "plain.obj").read_bytes() == (tmp_path / "pbr.obj").read_bytes()


@pytest.mark.parametrize("roughness, metallic, says", [
    ("ramp", None, "roughness and metallic go together"),
    ("short", "ramp", "roughness must have shape [96]"),
    ("ramp", "column", "metallic must have shape [96]"),
    ("ramp", "negative", "metallic must be finite values in [0, 1]"),
    ("nan", "ramp", "roughness must be finite values in [0, 1]"),
])
@pytest.mark.parametrize("suffix", [".ply", ".glb", ".obj"])
def test_a_bad_material_is_refused_in_one_line_and_nothing_is_written(tmp_path, mesh, roughness, metallic, says,
                                                                      suffix):
    count = len(mesh.vertices)
    arrays = {"ramp": np.linspace(0, 1, count), "short": np.zeros(count - 1), "column": np.zeros((count, 1)),
              "negative": np.full(count, -0.1), "nan": np.full(count, np.nan), None: None}
    path = tmp_path / f"mesh{suffix}"
    with pytest.raises(MeshError) as caught:
        save_mesh(mesh, path, roughness=arrays[roughness], metallic=arrays[metallic])
    assert says in str(caught.value) and "\n" not in str(caught.value) and str(path) in str(caught.value)
    assert not path.exists()


def test_load_vertex_material_follows_the_files_vertex_order_and_refuses_half_a_material(tmp_path, mesh):
    from text2mesh.io.files import load_vertex_material

    roughness, metallic = _material(len(mesh.vertices))
    path = tmp_path / "mesh.ply"
    save_mesh(mesh, path, roughness=roughness, metallic=metallic)
    loaded = load_mesh(path)
    read = load_vertex_material(path, loaded)
    np.testing.assert_array_equal(read[0], roughness[loaded.vertex_map])
    np.testing.assert_array_equal(read[1], metallic[loaded.vertex_map])
    # a mesh whose vertices the reader reordered: a reversed copy of the file's vertex list
    reversed_map = loaded.vertex_map[::-1].copy()
    np.testing.assert_array_equal(load_vertex_material(path, dataclasses.replace(loaded, vertex_map=reversed_map))[0],
                                  roughness[reversed_map])
    save_mesh(mesh, tmp_path / "plain.ply")
    assert load_vertex_material(tmp_path / "plain.ply", load_mesh(tmp_path / "plain.ply")) is None
    save_mesh(mesh, tmp_path / "mesh.obj", roughness=roughness, metallic=metallic)
    assert load_vertex_material(tmp_path / "mesh.obj", load_mesh(tmp_path / "mesh.obj")) is None
    text = "\n".join(["ply", "format ascii 1.0", "element vertex 3", "property float x", "property float y",
                      "property float z", "property float roughness", "element face 1",
                      "property list uchar int vertex_indices", "end_header",
                      "0 0 0 0.5", "1 0 0 0.5", "0 1 0 0.5", "3 0 1 2", ""])
    (tmp_path / "half.ply").write_text(text)
    with pytest.raises(MeshError, match="not both roughness and metallic"):
        load_vertex_material(tmp_path / "half.ply", load_mesh(tmp_path / "half.ply"))
