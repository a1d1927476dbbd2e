"""A whole run at bf16 against the same run at fp32, and the precision through config.json and --resume."""

import json

import pytest

from tests.pipeline.test_stylize_run import mesh_file, run_config  # noqa: F401 (a fixture)
from text2mesh.encoders import load_encoder
from text2mesh.errors import ConfigError
from text2mesh.pipeline.run.checkpoint import save_checkpoint
from text2mesh.pipeline.run.folders import RunFolder
from text2mesh.pipeline.settings.stylize import EncoderConfig, OptimConfig, OutputConfig, StylizeConfig
from text2mesh.pipeline.stylize import stylize

ITERATIONS = 24


@pytest.fixture(scope="module")
def demo():
    return load_encoder("demo")


def _demo_run(mesh, out, precision, iterations=ITERATIONS):
    return run_config(mesh, out, iterations, prompt="a red sphere", clip=EncoderConfig(encoder="demo", precision=precision),
                      optimizer=OptimConfig(iterations=iterations, seed=0, lr=0.02))


@pytest.mark.slow
def test_a_bf16_run_reaches_the_fp32_run_s_final_score(tmp_path, mesh_file, demo):  # noqa: F811
    """Margin: measured on a 2-core AVX2 CPU, the final scores were 0.614 (fp32) and 0.623 (bf16), a
    difference of 0.009, after rising from a first similarity of 0.047; the bound, 0.03, is about three
    times that difference and 5% of what the 24 iterations gain."""
    runs = {precision: stylize(_demo_run(mesh_file, tmp_path / precision, precision), encoder=demo)
            for precision in ("fp32", "bf16")}
    scores = {precision: result.final_score.mean for precision, result in runs.items()}
    log = [json.loads(line) for line in (tmp_path / "fp32" / "log.jsonl").read_text().splitlines()]
    assert scores["fp32"] - log[0]["sim_full"] > 0.3  # the run learned something to agree on
    assert abs(scores["bf16"] - scores["fp32"]) < 0.03, scores
    for precision in ("fp32", "bf16"):
        settings = json.loads((tmp_path / precision / "config.json").read_text())
        assert settings["clip"]["precision"] == precision and settings["resolved"]["precision"] == precision


def test_resume_keeps_the_precision_and_refuses_another(tmp_path, mesh_file, demo):  # noqa: F811
    out = tmp_path / "run"
    stylize(_demo_run(mesh_file, out, "bf16", iterations=2), encoder=demo)
    with pytest.raises(ConfigError, match="--precision fp32 would change its bf16"):
        stylize(StylizeConfig(resume=str(out), clip=EncoderConfig(precision="fp32"),
                              optimizer=OptimConfig(iterations=3)), encoder=demo,
                given={"resume", "precision", "iterations"})
    resumed = stylize(StylizeConfig(resume=str(out), optimizer=OptimConfig(iterations=3),
                                    output=OutputConfig(progress=False)), encoder=demo, given={"resume", "iterations"})
    assert resumed.completed and resumed.iterations == 3
    assert json.loads((out / "config.json").read_text())["resolved"]["precision"] == "bf16"


def test_a_run_saved_before_precision_was_recorded_resumes_in_fp32(tmp_path, mesh_file, demo):  # noqa: F811
    out = tmp_path / "run"
    stylize(_demo_run(mesh_file, out, "auto", iterations=2), encoder=demo)
    checkpoint = RunFolder(out).read_checkpoint()
    del checkpoint.config["clip"]["precision"]  # as a run written before --precision existed
    save_checkpoint(out / "field.pt", checkpoint)
    resumed = stylize(StylizeConfig(resume=str(out), optimizer=OptimConfig(iterations=3),
                                    output=OutputConfig(progress=False)), encoder=demo, given={"resume", "iterations"})
    assert resumed.completed
    assert json.loads((out / "config.json").read_text())["resolved"]["precision"] == "fp32"


def test_a_bad_precision_is_refused_before_any_work(tmp_path, mesh_file, demo):  # noqa: F811
    config = _demo_run(mesh_file, tmp_path / "run", "half")
    with pytest.raises(ConfigError, match="--precision must be one of auto, fp32, fp16, bf16, got 'half'"):
        stylize(config, encoder=demo)
    assert not (tmp_path / "run").exists()
