"""A ``--material pbr`` run end to end: its mesh files and textured copy carry the material, as apply's and bake's do."""

import dataclasses
import json
import struct

import numpy as np
import pytest

from tests.common import make_tiny_encoder
from tests.pipeline.test_stylize_run import mesh_file, run_config  # noqa: F401 - the module's mesh fixture
from text2mesh.io.ply import read_vertex_properties
from text2mesh.pipeline.apply import apply_run
from text2mesh.pipeline.bake import bake_run
from text2mesh.pipeline.outputs.finishing import TEXTURED_COPY, made_outputs
from text2mesh.pipeline.run.folders import ApplyFolder, RunFolder
from text2mesh.pipeline.stylize import stylize


def _glb_factors(path) -> tuple[float, float]:
    data = path.read_bytes()
    (length,) = struct.unpack_from("<I", data, 12)
    pbr = json.loads(data[20:20 + length])["materials"][0]["pbrMetallicRoughness"]
    return pbr["roughnessFactor"], pbr["metallicFactor"]


@pytest.fixture(scope="module")
def pbr_run(tmp_path_factory, mesh_file):
    out = tmp_path_factory.mktemp("pbr") / "run"
    config = run_config(mesh_file, out)
    config = dataclasses.replace(config, network=dataclasses.replace(config.network, material="pbr"),
                                 output=dataclasses.replace(config.output, texture=32))
    assert stylize(config, encoder=make_tiny_encoder()).completed
    return RunFolder(out)


def _material_of(folder) -> dict[str, np.ndarray]:
    return read_vertex_properties(folder.mesh_ply.read_bytes(), str(folder.mesh_ply), ("roughness", "metallic"))


def test_a_pbr_run_writes_its_material_into_mesh_ply_mesh_glb_and_the_textured_copy(pbr_run):
    material = _material_of(pbr_run)
    assert set(material) == {"roughness", "metallic"} and len(material["roughness"]) > 0
    # three iterations from the start values: near a plain dielectric, strictly inside (0, 1)
    assert 0.6 < material["roughness"].min() <= material["roughness"].max() < 0.8
    assert 0 < material["metallic"].min() <= material["metallic"].max() < 0.1
    roughness, metallic = _glb_factors(pbr_run.meshes[2])
    assert roughness == pytest.approx(material["roughness"].mean(), abs=1e-6)
    assert metallic == pytest.approx(material["metallic"].mean(), abs=1e-6)
    copy = pbr_run.textured
    assert copy.complete(material=True)
    texture = pbr_run.read_record().texture
    assert texture["material"]["roughness"] == pytest.approx(material["roughness"].mean(), abs=0.02)
    assert made_outputs(pbr_run, [TEXTURED_COPY], texture) == [TEXTURED_COPY]


def test_a_pbr_copy_missing_a_material_map_is_made_again_on_resume(pbr_run):
    texture = pbr_run.read_record().texture
    saved = pbr_run.textured.metallic.read_bytes()
    pbr_run.textured.metallic.unlink()
    try:
        assert made_outputs(pbr_run, [TEXTURED_COPY], texture) == []  # incomplete: resume bakes it again
    finally:
        pbr_run.textured.metallic.write_bytes(saved)


@pytest.mark.parametrize("bake", ["interpolate", "field"])
def test_apply_and_bake_carry_the_material(pbr_run, mesh_file, tmp_path, bake):
    applied = ApplyFolder(tmp_path / "applied")
    apply_run(pbr_run.path, mesh_file, applied.path, max_faces=100_000, texture=32, bake=bake, preview_size=32)
    ours, theirs = _material_of(applied), _material_of(pbr_run)
    np.testing.assert_allclose(ours["roughness"], theirs["roughness"], atol=1e-5)  # the same field on the same mesh
    np.testing.assert_allclose(ours["metallic"], theirs["metallic"], atol=1e-5)
    assert applied.textured.complete(material=True)
    record = json.loads(applied.record_file.read_text())
    assert set(record["texture"]["material"]) == {"roughness", "metallic"}
    result = bake_run(pbr_run.path, 32, bake)
    assert result.record["bake"] == bake and set(result.record["material"]) == {"roughness", "metallic"}
    assert pbr_run.textured.complete(material=True)


def test_a_pbr_run_records_its_fixed_rig_and_evaluate_scores_its_material_under_it(pbr_run):
    import torch

    from text2mesh.io import load_mesh
    from text2mesh.io.files import load_vertex_material
    from text2mesh.pipeline.evaluate import evaluate_run
    from text2mesh.pipeline.outputs.score import multiview_score
    from text2mesh.pipeline.render.lights import LightRig, studio_rig
    from text2mesh.pipeline.render.shading import Material

    record = pbr_run.read_record()
    recorded, studio = LightRig.from_json(record.resolved.lights), studio_rig()
    assert torch.equal(recorded.directions, studio.directions) and torch.equal(recorded.colors, studio.colors)
    encoder = make_tiny_encoder()
    metrics = evaluate_run(pbr_run.path, encoder)
    mesh = load_mesh(pbr_run.mesh_ply, frame=record.config.frame, up=record.up)
    roughness, metallic = load_vertex_material(pbr_run.mesh_ply, mesh)
    np.testing.assert_array_equal(roughness, _material_of(pbr_run)["roughness"][mesh.vertex_map].astype(np.float32))
    vertices, faces = torch.as_tensor(mesh.vertices), torch.as_tensor(mesh.faces)
    colors = torch.as_tensor(mesh.colors)
    views = {"camera_distance": record.config.views.camera_distance, "background": record.background}
    shaded, _ = multiview_score(vertices, faces, colors, encoder, record.config.prompt, **views,
                                material=Material(torch.from_numpy(roughness), torch.from_numpy(metallic)))
    diffuse, _ = multiview_score(vertices, faces, colors, encoder, record.config.prompt, **views)
    assert metrics.mes == pytest.approx(shaded, abs=1e-6)
    assert abs(shaded - diffuse) > 1e-4  # the material's shading is what was scored, not the diffuse light
