"""A ``--material pbr`` textured copy's files, read back by the tools users open them with: the Khronos glTF
validator, trimesh, and (in test_material_blender.py) Blender's importers."""

import json
import struct

import numpy as np
import pytest
import trimesh
from PIL import Image

from tests.common import procedural
from tests.gltf import validate_gltf
from text2mesh.io import mesh_from_arrays
from text2mesh.io.images import to_uint8
from text2mesh.io.mesh import Normalization
from text2mesh.io.uv import unwrap
from text2mesh.pipeline.outputs.texture_bake import bake_maps
from text2mesh.pipeline.outputs.textured import write_textured
from text2mesh.pipeline.run.folders import RunFolder

SIZE = 64


def bake_pbr_sphere(size: int = SIZE, material: bool = True):
    """A sphere with a colour ramp, a relief and (with ``material``) roughness and metallic gradients, baked."""
    mesh = mesh_from_arrays(*procedural.icosphere(2), frame="sphere")
    layout = unwrap(mesh.vertices, mesh.faces, size)
    colors = np.clip(0.5 + 0.4 * mesh.vertices * [1.0, -1.0, 0.5], 0, 1)
    extra = {}
    if material:
        extra = {"roughness": np.clip(0.5 + 0.45 * mesh.vertices[:, 1], 0, 1),
                 "metallic": np.clip(0.5 - 0.45 * mesh.vertices[:, 0], 0, 1)}
    bake = bake_maps(mesh.vertices, mesh.normals, mesh.faces, layout, size=size, colors=colors,
                     displacement=0.04 * mesh.vertices[:, 1], **extra)
    return mesh, bake


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    mesh, bake = bake_pbr_sphere()
    folder = tmp_path_factory.mktemp("pbr")
    frame = Normalization(center=np.array([1.0, -2.0, 0.5]), scale=3.0)
    result = write_textured(RunFolder(folder).textured, bake, mesh.vertices, frame)
    return RunFolder(folder).textured, bake, result


def _glb_json(path) -> dict:
    data = path.read_bytes()
    (length,) = struct.unpack_from("<I", data, 12)
    return json.loads(data[20:20 + length])


def test_the_pbr_glb_passes_the_khronos_validator_with_its_three_textures(written):
    copy, _, _ = written
    (report,) = validate_gltf(copy.glb)
    assert report["errors"] == 0 and report["warnings"] == 0, report["messages"]
    document = _glb_json(copy.glb)
    (material,) = document["materials"]
    pbr = material["pbrMetallicRoughness"]
    assert pbr["metallicRoughnessTexture"] == {"index": 2} and pbr["baseColorTexture"] == {"index": 0}
    assert material["normalTexture"] == {"index": 1}
    assert pbr["metallicFactor"] == 1.0 and pbr["roughnessFactor"] == 1.0  # the texture holds the values
    assert len(document["textures"]) == len(document["images"]) == 3


def test_trimesh_reads_the_metallic_roughness_texture_as_the_baked_maps(written):
    copy, bake, _ = written
    material = trimesh.load(copy.glb, force="mesh", process=False).visual.material
    assert isinstance(material, trimesh.visual.material.PBRMaterial)
    assert material.metallicFactor == 1.0 and material.roughnessFactor == 1.0
    packed = np.asarray(material.metallicRoughnessTexture.convert("RGB"))
    np.testing.assert_array_equal(packed[..., 0], 255)  # R unused, as glTF leaves it
    np.testing.assert_array_equal(packed[..., 1], to_uint8(bake.roughness))
    np.testing.assert_array_equal(packed[..., 2], to_uint8(bake.metallic))
    assert np.abs(packed[..., 1] / 255 - bake.roughness).max() <= 0.5 / 255 + 1e-6
    np.testing.assert_array_equal(np.asarray(material.baseColorTexture.convert("RGB")), to_uint8(bake.color))
    assert material.normalTexture is not None
    # the file beside the GLB is the same packed image; the OBJ's maps are one grayscale channel each
    np.testing.assert_array_equal(np.asarray(Image.open(copy.metallic_roughness)), packed)
    for path, values in ((copy.roughness, bake.roughness), (copy.metallic, bake.metallic)):
        image = Image.open(path)
        assert image.mode == "L" and image.size == (SIZE, SIZE)
        np.testing.assert_array_equal(np.asarray(image), to_uint8(values))


def test_the_mtl_uses_the_pbr_extension_and_its_maps_lie_beside_it(written):
    copy, bake, result = written
    lines = copy.mtl.read_text().splitlines()
    statements = {line.split()[0]: line.split()[1:] for line in lines if line and not line.startswith("#")}
    means = result.record["material"]
    assert float(statements["Pr"][0]) == pytest.approx(means["roughness"], abs=1e-6)
    assert float(statements["Pm"][0]) == pytest.approx(means["metallic"], abs=1e-6)
    assert statements["map_Pr"] == [copy.roughness.name] and statements["map_Pm"] == [copy.metallic.name]
    assert statements["map_Kd"] == [copy.color.name] and statements["disp"] == [copy.displacement.name]
    for name in ("map_Kd", "norm", "disp", "map_Pr", "map_Pm"):
        assert (copy.mtl.parent / statements[name][0]).is_file()
    # the means are over the charts' texels, the map's surface
    assert means == {"roughness": pytest.approx(float(bake.roughness[bake.coverage].mean())),
                     "metallic": pytest.approx(float(bake.metallic[bake.coverage].mean()))}
    assert 0.3 < means["roughness"] < 0.7 and 0.3 < means["metallic"] < 0.7
    # and the OBJ itself is the diffuse copy's: trimesh reads it with its texture
    loaded = trimesh.load(copy.obj, force="mesh", process=False, maintain_order=True)
    assert len(loaded.faces) == len(bake.layout.faces)


def test_the_record_and_the_files_name_the_material(written):
    copy, _, result = written
    assert set(result.record["material"]) == {"roughness", "metallic"}
    json.dumps(result.record)
    assert set(copy.written(material=True)) - {copy.render} == set(result.files)
    assert not copy.render.exists() and not copy.complete(material=True)  # texture_style adds the render


def test_a_diffuse_copy_has_no_material_and_replaces_one_whole(tmp_path):
    mesh, bake = bake_pbr_sphere()
    copy = RunFolder(tmp_path).textured
    write_textured(copy, bake, mesh.vertices, Normalization())
    assert all(path.is_file() for path in copy.material_maps)
    _, diffuse = bake_pbr_sphere(material=False)
    result = write_textured(copy, diffuse, mesh.vertices, Normalization())
    assert "material" not in result.record and not any(path.exists() for path in copy.material_maps)
    document = _glb_json(copy.glb)
    pbr = document["materials"][0]["pbrMetallicRoughness"]
    assert "metallicRoughnessTexture" not in pbr and pbr["metallicFactor"] == 0.0 and pbr["roughnessFactor"] == 1.0
    assert len(document["images"]) == 2
    text = copy.mtl.read_text()
    assert "Pr " not in text and "map_Pm" not in text
