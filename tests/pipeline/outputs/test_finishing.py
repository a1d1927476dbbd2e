"""The finishing phase: the trained state is saved first, an interrupt in any output stage is resumable,
and a failed optional output is named while the rest are made."""

import dataclasses
import json
import os
import signal

import pytest

from tests.common import make_tiny_encoder
from tests.pipeline.test_stylize_run import RUN_FILES, mesh_file, run_config  # noqa: F401 - the module's mesh fixture
from text2mesh.io import load_mesh
from text2mesh.pipeline.apply import apply_style
from text2mesh.pipeline.bake import bake_run
from text2mesh.pipeline.outputs import finishing
from text2mesh.pipeline.run.folders import RunFolder
from text2mesh.pipeline.settings.stylize import OutputConfig, StylizeConfig
from text2mesh.pipeline.stylize import stylize

MESHES = ("mesh.ply", "mesh.obj", "mesh.glb")


@pytest.fixture(scope="module")
def encoder():
    # At the precision a run resolves (auto: bf16 on a CPU with bf16 instructions), so that a run uses
    # this very object: a copy at another precision would carry a test's patched encode_image along,
    # bound to this one's arithmetic.
    return make_tiny_encoder().at_precision("auto")


def textured_config(mesh_file, out, iterations=3):
    config = run_config(mesh_file, out, iterations)
    return dataclasses.replace(config, output=dataclasses.replace(config.output, texture=32))


@pytest.fixture(scope="module")
def reference(tmp_path_factory, mesh_file, encoder):
    """An uninterrupted run: what every interrupted-and-resumed run must equal."""
    out = tmp_path_factory.mktemp("reference") / "run"
    result = stylize(textured_config(mesh_file, out), encoder=encoder)
    assert result.completed
    return out


def resume(out, encoder):
    return stylize(StylizeConfig(resume=str(out), output=OutputConfig(progress=False)), encoder=encoder)


def interrupting(real):
    """``real`` with a real SIGINT delivered while it runs (the stage's work is then abandoned)."""
    def wrapper(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)
        return real(*args, **kwargs)
    return wrapper


@pytest.fixture
def ctrl_c_raises():
    """SIGINT raises KeyboardInterrupt, as in a command-line process (a test worker may have changed it)."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


STAGES = {  # where each finishing stage can be interrupted
    "final score": (finishing, "final_score"),
    "turntable": (finishing, "save_gif"),
    "textured copy": (finishing, "texture_style"),
    "plot": (finishing, "plot_log"),
}


@pytest.mark.parametrize("stage", list(STAGES))
def test_an_interrupt_while_finishing_keeps_the_run_and_resume_makes_only_the_outputs(
        tmp_path, mesh_file, encoder, reference, monkeypatch, stage, caplog, ctrl_c_raises):
    module, name = STAGES[stage]
    monkeypatch.setattr(module, name, interrupting(getattr(module, name)))
    out = tmp_path / "run"
    stopped = stylize(textured_config(mesh_file, out), encoder=encoder)
    monkeypatch.undo()
    assert not stopped.completed and stopped.outputs_missing and stopped.iterations == 3
    saved = RunFolder(out).read_checkpoint()
    assert saved.iteration == 3 and "final_score" not in saved.config
    for mesh in MESHES:  # saved before the outputs were begun
        assert (out / mesh).read_bytes() == (reference / mesh).read_bytes()

    calls, remade = [], []
    monkeypatch.setattr(encoder, "encode_image", lambda images, real=encoder.encode_image: calls.append(1) or real(images))
    for other, (where, function) in STAGES.items():  # which stages the resume runs again
        if other != "final score":
            real = getattr(where, function)
            monkeypatch.setattr(where, function, lambda *a, real=real, other=other, **k: remade.append(other) or real(*a, **k))
    meshes_saved = {mesh: (out / mesh).stat().st_mtime_ns for mesh in MESHES}
    with caplog.at_level("INFO", logger="text2mesh"):
        finished = resume(out, encoder)
    monkeypatch.undo()
    assert finished.completed and finished.iterations == 3
    # only the outputs from the interrupted one on are made; the trained meshes are not written again
    order = list(STAGES)[1:]
    assert remade == order[max(order.index(stage), 0) if stage in order else 0:]
    assert {mesh: (out / mesh).stat().st_mtime_ns for mesh in MESHES} == meshes_saved
    assert "all 3 iterations are done; making the missing outputs (no retraining)" in caplog.text
    assert len(calls) == 1  # the final score's one batch: no training iteration ran
    for name in (*MESHES, "render.png", "turntable.gif", *(getattr(RunFolder(".").textured, k).name for k in ("glb", "color"))):
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
    settings = json.loads((out / "config.json").read_text())
    assert settings["final_score"] == json.loads((reference / "config.json").read_text())["final_score"]
    assert settings["outputs_made"] == ["render.png", "turntable.gif", "the textured copy", "loss.png"]
    assert resume(out, encoder).already_complete


def test_resume_makes_again_the_optional_outputs_that_failed_and_only_those(tmp_path, mesh_file, encoder, monkeypatch):
    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    out = tmp_path / "run"
    monkeypatch.setattr(finishing, "save_gif", full_disk)
    with pytest.warns(UserWarning, match="turntable.gif was not made"):
        assert stylize(textured_config(mesh_file, out), encoder=encoder).completed
    monkeypatch.undo()
    textured = []
    monkeypatch.setattr(finishing, "texture_style", lambda *a, **k: textured.append(1))
    again = resume(out, encoder)
    assert again.completed and not again.already_complete and not textured
    settings = json.loads((out / "config.json").read_text())
    assert (out / "turntable.gif").is_file() and "skipped_outputs" not in settings and "texture" in settings
    assert resume(out, encoder).already_complete


def test_a_stop_request_during_the_last_iteration_is_honoured(tmp_path, mesh_file, encoder, reference):
    polls = []

    def stop_on_the_last():
        polls.append(1)
        return len(polls) >= 3  # polled once per iteration: the third is the last

    stopped = stylize(textured_config(mesh_file, tmp_path / "run"), encoder=encoder, stop=stop_on_the_last)
    assert not stopped.completed and stopped.outputs_missing and stopped.iterations == 3
    assert not (tmp_path / "run" / "render.png").exists()
    finished = resume(tmp_path / "run", encoder)
    assert finished.completed
    assert (tmp_path / "run" / "mesh.ply").read_bytes() == (reference / "mesh.ply").read_bytes()
    # the finished run is a run like any other: apply and bake take it
    styled = apply_style(tmp_path / "run", load_mesh(mesh_file))
    assert styled.mesh.colors.shape == (len(styled.mesh.vertices), 3)
    assert bake_run(tmp_path / "run", 16, "interpolate").record["size"] == 16


def test_a_textured_copy_that_fails_halfway_leaves_none_of_its_files(tmp_path, mesh_file, encoder, monkeypatch):
    from text2mesh.pipeline.outputs import textured

    def no_render(*args, **kwargs):  # the maps and meshes are written, then the check render fails
        raise MemoryError("out of memory")

    monkeypatch.setattr(textured, "render_textured", no_render)
    with pytest.warns(UserWarning, match=r"the textured copy was not made \(MemoryError: out of memory\)"):
        result = stylize(textured_config(mesh_file, tmp_path / "run"), encoder=encoder)
    assert result.completed and not [path for path in RunFolder(tmp_path / "run").textured.files if path.exists()]
    assert (tmp_path / "run" / "turntable.gif").is_file() and "texture" not in json.loads(
        (tmp_path / "run" / "config.json").read_text())


def test_a_failed_optional_output_is_named_and_the_rest_are_made(tmp_path, mesh_file, encoder, monkeypatch):
    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(finishing, "save_gif", full_disk)
    with pytest.warns(UserWarning, match=r"turntable.gif was not made \(OSError: .*No space left on device\); "
                                          r"the other outputs are"):
        result = stylize(textured_config(mesh_file, tmp_path / "run"), encoder=encoder)
    out = tmp_path / "run"
    assert result.completed and not (out / "turntable.gif").exists()
    assert all((out / name).is_file() for name in (*MESHES, "render.png", "field.pt", "loss.png", RunFolder(out).textured.glb.name))
    settings = json.loads((out / "config.json").read_text())
    assert "OSError" in settings["skipped_outputs"]["turntable.gif"] and "final_score" in settings
    assert set(RUN_FILES) - {p.name for p in out.iterdir()} == {"turntable.gif"}


def test_the_command_line_says_only_the_outputs_are_left(tmp_path, mesh_file, monkeypatch, capsys):
    import cli

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(finishing, "final_score", interrupted)
    out = tmp_path / "run"
    status = cli.main(["stylize", str(mesh_file), "a red sphere", "--encoder", "demo", "--anchor", "90", "10",
                       "--iterations", "2", "--no-progress", "--texture", "0", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 130
    assert err[-1] == (f"stopped after iteration 2; checkpoint and current mesh in {out}; every iteration is done, "
                       f"make the outputs with: {cli._invoked()} stylize --resume {out}")
