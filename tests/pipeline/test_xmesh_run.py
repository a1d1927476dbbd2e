"""Whole ``--field xmesh`` runs in-process: stylize, resume, apply and bake with X-Mesh's field."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from tests.common import procedural
from tests.pipeline.test_stylize_run import encoder, mesh_file, run_config  # noqa: F401 - its fixtures
from text2mesh.errors import ConfigError
from text2mesh.io import load_mesh
from text2mesh.pipeline.apply import apply_run
from text2mesh.pipeline.bake import bake_run
from text2mesh.pipeline.batch.jobs import read_jobs
from text2mesh.pipeline.morph import morph_runs
from text2mesh.pipeline.field.xmesh import XMeshField
from text2mesh.pipeline.run.folders import RunFolder, load_field
from text2mesh.pipeline.settings.stylize import FieldConfig, OutputConfig, StylizeConfig
from text2mesh.pipeline.stylize import stylize

XMESH = FieldConfig(width=32, n_frequencies=16, architecture="xmesh", displacement="free", progressive=False)


def xmesh_config(mesh_file, out, iterations=3, **changes):
    return run_config(mesh_file, out, iterations, network=XMESH, **changes)


def test_stylize_resume_apply_and_bake(tmp_path, mesh_file, encoder):
    whole = stylize(xmesh_config(mesh_file, tmp_path / "whole", 4), encoder=encoder).out_dir
    first = stylize(xmesh_config(mesh_file, tmp_path / "parts", 2), encoder=encoder).out_dir
    resumed = stylize(StylizeConfig(resume=str(first), optimizer=dataclasses.replace(
        xmesh_config(mesh_file, first).optimizer, iterations=4), output=OutputConfig(progress=False)),
        encoder=encoder, given={"iterations"})
    assert resumed.completed and resumed.iterations == 4
    assert (first / "mesh.ply").read_bytes() == (whole / "mesh.ply").read_bytes()  # resume continues bit for bit

    saved, record, model = load_field(whole)
    assert isinstance(model, XMeshField) and record.config.network.architecture == "xmesh"
    prompt = encoder.encode_text(["a red sphere"]).float().cpu()
    assert torch.equal(saved.model["conditioning"], prompt)  # the raw text embedding, stored in field.pt
    assert saved.model["gate_points"].shape == (len(load_mesh(mesh_file).vertices), 3)

    # exported as trained: v + d with the free 3-vector (not X-Mesh's export, v + n * d)
    exported, source = load_mesh(whole / "mesh.ply", frame=None), load_mesh(mesh_file, frame=None)
    moved = np.linalg.norm(exported.vertices - source.vertices, axis=1) / 3  # the file is 3x the unit sphere
    assert 0 < moved.max() <= 0.1 + 1e-5

    same = apply_run(whole, mesh_file, tmp_path / "same", max_faces=10_000)  # the run's own mesh comes back
    applied = load_mesh(same.out_dir / "mesh.ply", frame=None)
    assert np.abs(applied.vertices - exported.vertices).max() < 1e-4
    assert np.abs(applied.colors - exported.colors).max() < 2 / 255

    result = bake_run(whole, 32, "field")  # the field at the texels: the free offset's normal part as the height
    assert result.record["bake"] == "field" and (whole / "texture.png").exists()

    morphed = morph_runs(whole, first, tmp_path / "morph", steps=2, frame_size=32)  # two xmesh runs, one mesh
    assert (morphed.out_dir / "morph_000.ply").read_bytes() == (whole / "mesh.ply").read_bytes()


def test_a_jobs_file_sets_the_field_and_the_displacement(tmp_path, mesh_file):
    jobs = tmp_path / "jobs.csv"
    jobs.write_text(f"mesh,prompt,architecture,displacement\n{mesh_file},a red sphere,xmesh,free\n"
                    f"{mesh_file},a red sphere,nsf,normal\n")
    xmesh, nsf = read_jobs(jobs, StylizeConfig(), set())
    assert (xmesh.config.network.architecture, xmesh.config.network.displacement) == ("xmesh", "free")
    assert nsf.config.network.architecture == "nsf" and xmesh.id != nsf.id


def test_regions_condition_each_region_on_its_prompt(tmp_path, encoder):
    vertices, faces = procedural.icosphere(2)
    labels = (vertices[faces].mean(axis=1)[:, 1] > 0.3).astype(np.int64)  # the top cap is the seat
    mesh = tmp_path / "parts.obj"
    mesh.write_text(procedural.parts_obj(vertices, faces, labels, ["body", "seat"]))
    config = xmesh_config(mesh, tmp_path / "run", 2, prompt="a blue chair",
                          regions=(("seat", "a red seat"),), region_heads=False)
    run = stylize(config, encoder=encoder).out_dir
    saved, _, model = load_field(run)
    rows = saved.model["conditioning"]
    assert rows.shape[0] == 2 and torch.equal(rows[1], encoder.encode_text(["a red seat"]).float()[0].cpu())
    assert set(saved.model["vertex_conditions"].unique().tolist()) == {0, 1}
    with pytest.raises(ConfigError, match="conditioned"):
        apply_run(run, mesh, tmp_path / "applied", max_faces=10_000)
    with pytest.raises(ConfigError, match="--bake field"):
        bake_run(run, 32, "field")
    assert bake_run(run, 32, "interpolate").record["bake"] == "interpolate"


def test_image_and_mesh_targets_condition_with_their_embeddings(tmp_path, mesh_file, encoder):
    from PIL import Image

    image = tmp_path / "target.png"
    Image.fromarray(np.full((40, 40, 3), (220, 30, 30), np.uint8)).save(image)
    run = stylize(xmesh_config(mesh_file, tmp_path / "image", 1, prompt=None, image=str(image)),
                  encoder=encoder).out_dir
    assert load_field(run)[0].model["conditioning"].shape == (1, encoder.embed_dim)
    run = stylize(xmesh_config(mesh_file, tmp_path / "mesh", 1, prompt=None, target_meshes=(str(mesh_file),)),
                  encoder=encoder).out_dir
    row = load_field(run)[0].model["conditioning"]
    assert row.shape == (1, encoder.embed_dim) and torch.isfinite(row).all()
    assert json.loads((run / "config.json").read_text())["network"]["displacement"] == "free"
