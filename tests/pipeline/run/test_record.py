"""config.json as a typed record: round trip, the records written before the schema key, later schemas refused."""

import json

import pytest
import torch

from tests.pipeline.test_stylize_run import mesh_file, run_config  # noqa: F401 (a fixture)
from text2mesh.encoders import load_encoder
from text2mesh.errors import ConfigError
from text2mesh.pipeline.evaluate import evaluate_run
from text2mesh.pipeline.run.checkpoint import Checkpoint, save_checkpoint
from text2mesh.pipeline.run.folders import RunFolder
from text2mesh.pipeline.run.record import RECORD_SCHEMA, MeshFrame, Resolved, RunRecord
from text2mesh.pipeline.settings.stylize import EncoderConfig, OptimConfig, OutputConfig, StylizeConfig, ViewConfig
from text2mesh.pipeline.stylize import stylize


def _record() -> RunRecord:
    config = StylizeConfig(mesh="/data/vase.obj", prompt="a vase made of brick", up="+z",
                           views=ViewConfig(anchor=(30.0, 10.0), render_size=64))
    resolved = Resolved(device="cpu", precision="bf16", anchor_source="searched", encoder={"name": "demo"},
                        targets=["text: a vase made of brick"],
                        mesh=MeshFrame(vertices=12, faces=20, center=[0.5, 0.0, -1.0], scale=2.5, fingerprint="ab"),
                        export_fit={"center": [0.0, 0.1, 0.0], "scale": 1.02})
    return RunRecord(config, resolved, final_score={"mean": 0.3, "targets": {"a": 0.3}}, texture={"size": 256})


def test_a_record_written_and_read_back_is_the_same(tmp_path):
    record = _record()
    path = RunFolder(tmp_path).write_record(record)
    data = json.loads(path.read_text())
    assert data["schema"] == RECORD_SCHEMA and data["prompt"] == "a vase made of brick"
    assert data["resolved"]["mesh"]["center"] == [0.5, 0.0, -1.0] and data["views"]["anchor"] == [30.0, 10.0]
    again = RunFolder(tmp_path).read_record()
    assert again.to_json() == record.to_json()
    assert again.finished and again.anchor == (30.0, 10.0) and again.up == "+z" and again.texture == {"size": 256}
    normalization = again.source_normalization(tmp_path)
    assert normalization.scale == 2.5 and list(normalization.center) == [0.5, 0.0, -1.0] and normalization.up == "+z"
    assert "skipped_outputs" not in data  # an outcome that did not happen is not written


def test_a_record_from_before_the_schema_key_reads_with_the_defaults_it_implies(tmp_path):
    data = _record().to_json()
    for key in ("schema", "up", "final_score"):
        del data[key]
    del data["clip"]["precision"]
    (tmp_path / "config.json").write_text(json.dumps(data))
    record = RunFolder(tmp_path).read_record()
    assert record.schema == 1 and record.up == "+y" and record.config.clip.precision == "fp32"
    assert not record.finished and record.resolved.mesh.fingerprint == "ab"


def test_a_record_of_a_later_schema_is_refused_in_one_line(tmp_path):
    data = _record().to_json()
    data["schema"] = RECORD_SCHEMA + 1
    (tmp_path / "config.json").write_text(json.dumps(data))
    with pytest.raises(ConfigError, match=rf"record schema {RECORD_SCHEMA + 1}; this version reads 1 to "
                                          rf"{RECORD_SCHEMA}\); use that version") as raised:
        RunFolder(tmp_path).read_record()
    assert "\n" not in str(raised.value)
    assert RunFolder(tmp_path).read_record_or_none() is None


def test_resuming_a_run_of_a_later_schema_is_refused_before_anything_is_written(tmp_path):
    data = _record().to_json()
    data["schema"] = RECORD_SCHEMA + 1
    checkpoint = Checkpoint(config=data, anchor=(30.0, 10.0), iteration=1, model={}, optimizer={}, scheduler={},
                            generator=torch.Generator().get_state(), log=[], n_vertices=12, encoder="x")
    save_checkpoint(tmp_path / "field.pt", checkpoint)
    with pytest.raises(ConfigError, match="record schema"):
        stylize(StylizeConfig(resume=str(tmp_path)))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["field.pt"]


def test_an_unreadable_record_names_the_file_and_the_fix(tmp_path):
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(ConfigError, match=r"config.json is not readable JSON .*; remove it"):
        RunFolder(tmp_path).read_record(fix="remove it")
    assert RunFolder(tmp_path / "missing").read_record() is None


def test_a_run_written_before_the_schema_key_resumes_and_is_evaluated(tmp_path, mesh_file):  # noqa: F811
    demo = load_encoder("demo")
    out = tmp_path / "run"
    stylize(run_config(mesh_file, out, 2, prompt="a red sphere", clip=EncoderConfig(encoder="demo")), encoder=demo)
    checkpoint = RunFolder(out).read_checkpoint()
    del checkpoint.config["schema"]  # both copies of the record as a version-1 run wrote them
    save_checkpoint(out / "field.pt", checkpoint)
    written = json.loads((out / "config.json").read_text())
    del written["schema"]
    (out / "config.json").write_text(json.dumps(written))
    assert evaluate_run(out, demo).prompt == "a red sphere"  # read as it is
    resumed = stylize(StylizeConfig(resume=str(out), optimizer=OptimConfig(iterations=3),
                                    output=OutputConfig(progress=False)), encoder=demo, given={"resume", "iterations"})
    assert resumed.completed and resumed.iterations == 3
    assert json.loads((out / "config.json").read_text())["schema"] == RECORD_SCHEMA  # and rewritten as schema 2
