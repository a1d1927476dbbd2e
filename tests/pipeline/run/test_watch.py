"""The live preview: preview.ply and preview.json change during a run, are never seen half-written, and end as mesh.ply."""

import dataclasses
import hashlib
import json
import threading

import pytest

from tests.common import make_tiny_encoder
from tests.pipeline.test_stylize_run import mesh_file, run_config  # noqa: F401 (a fixture)
from text2mesh.io import load_mesh
from text2mesh.pipeline.run.folders import RunFolder
from text2mesh.pipeline.run.watch import describe_preview, preview_interval
from text2mesh.pipeline.stylize import stylize


def _with_previews(config, every):
    return dataclasses.replace(config, output=dataclasses.replace(config.output, preview_every=every))


def test_the_default_interval_is_about_two_percent_of_the_run():
    assert preview_interval(None, 1500) == 30 and preview_interval(None, 300) == 6
    assert preview_interval(None, 10) == 1 and preview_interval(None, 1) == 1  # at least every iteration
    assert preview_interval(0, 1500) == 0 and preview_interval(7, 1500) == 7


def test_a_reader_sees_the_preview_change_whole_and_it_ends_as_mesh_ply(tmp_path, mesh_file):  # noqa: F811
    out = tmp_path / "run"
    config = _with_previews(run_config(mesh_file, out, iterations=16), 1)
    seen, torn, states, done = [], [], [], threading.Event()

    def read_while_it_runs():
        while not done.is_set():
            ply, state = out / "preview.ply", out / "preview.json"
            if not (ply.is_file() and state.is_file()):
                continue
            try:
                data = ply.read_bytes()
                states.append(json.loads(state.read_text()))
                mesh = load_mesh(ply, frame=None)
            except Exception as error:  # noqa: BLE001 - any failure to read is what this test catches
                torn.append(repr(error))
                continue
            if len(mesh.vertices) != 162:  # the icosphere's: a partial file reads short, or not at all
                torn.append(f"{len(mesh.vertices)} vertices")
            digest = hashlib.sha256(data).hexdigest()
            if not seen or seen[-1] != digest:
                seen.append(digest)

    reader = threading.Thread(target=read_while_it_runs)
    reader.start()
    try:
        result = stylize(config, encoder=make_tiny_encoder())
    finally:
        done.set()
        reader.join()
    assert result.completed and torn == []
    assert len(seen) >= 3  # it changed while the run trained (15 previews and mesh.ply's copy were written)
    running = [s for s in states if s["state"] == "running"]
    assert running and all(s["iterations"] == 16 and 1 <= s["iteration"] < 16 for s in running)  # "k of 16"
    assert (out / "preview.ply").read_bytes() == (out / "mesh.ply").read_bytes()
    state = RunFolder(out).read_preview_state()
    assert state["state"] == "finished" and state["iteration"] == state["iterations"] == 16
    assert state["similarity"] == pytest.approx(json.loads((out / "log.jsonl").read_text().splitlines()[-1])["similarity"])
    assert describe_preview(state).startswith("iteration 16 of 16, similarity ") and describe_preview(state).endswith(
        ", finished")


def test_a_stopped_run_s_preview_is_its_checkpointed_mesh(tmp_path, mesh_file):  # noqa: F811
    out = tmp_path / "run"
    result = stylize(_with_previews(run_config(mesh_file, out, iterations=6), 2), encoder=make_tiny_encoder(),
                     stop=lambda: True)
    assert not result.completed and result.iterations == 1
    assert (out / "preview.ply").read_bytes() == (out / "mesh.ply").read_bytes()
    assert RunFolder(out).read_preview_state() == {"iteration": 1, "iterations": 6, "similarity": pytest.approx(
        json.loads((out / "log.jsonl").read_text())["similarity"]), "state": "stopped"}


def test_no_preview_is_written_with_preview_every_0(tmp_path, mesh_file):  # noqa: F811
    out = tmp_path / "run"
    stylize(_with_previews(run_config(mesh_file, out, iterations=2), 0), encoder=make_tiny_encoder())
    assert not (out / "preview.ply").exists() and not (out / "preview.json").exists()
    assert RunFolder(out).read_preview_state() is None


def test_a_negative_interval_is_refused_in_one_line(tmp_path, mesh_file):  # noqa: F811
    from text2mesh.errors import ConfigError

    with pytest.raises(ConfigError, match=r"--preview-every must be an integer >= 0, got -1"):
        stylize(_with_previews(run_config(mesh_file, tmp_path / "run"), -1), encoder=make_tiny_encoder())
    assert not (tmp_path / "run").exists()



def test_a_live_view_of_a_fresh_run_reads_its_up_axis_and_anchor(tmp_path, mesh_file):  # noqa: F811
    from text2mesh.pipeline import viewer

    out = tmp_path / "run"
    config = _with_previews(dataclasses.replace(run_config(mesh_file, out, iterations=8), up="+z"), 1)
    seen, done = [], threading.Event()

    def view_while_it_runs():
        while not done.is_set():
            if (out / "preview.json").is_file() and RunFolder(out).read_preview_state()["state"] == "running":
                target = viewer.resolve_target(out)
                seen.append((target.mesh_path.name, target.up, target.anchor))

    reader = threading.Thread(target=view_while_it_runs)
    reader.start()
    try:
        stylize(config, encoder=make_tiny_encoder())
    finally:
        done.set()
        reader.join()
    assert seen and set(seen) == {("preview.ply", "+z", (90.0, 10.0))}  # the run's record, from the start


def test_a_resumed_run_takes_preview_every_from_its_command_line(tmp_path, mesh_file):  # noqa: F811
    from text2mesh.pipeline.settings.stylize import OptimConfig, OutputConfig, StylizeConfig

    out = tmp_path / "run"
    stylize(_with_previews(run_config(mesh_file, out, iterations=2), 0), encoder=make_tiny_encoder())
    assert not (out / "preview.json").exists()
    stylize(StylizeConfig(resume=str(out), optimizer=OptimConfig(iterations=4),
                          output=OutputConfig(preview_every=1, progress=False)),
            encoder=make_tiny_encoder(), given={"resume", "iterations", "preview_every"})
    assert RunFolder(out).read_preview_state()["state"] == "finished"
    assert json.loads((out / "config.json").read_text())["output"]["preview_every"] == 1


def test_a_failed_run_s_preview_says_stopped(tmp_path, mesh_file, monkeypatch):  # noqa: F811
    from text2mesh.pipeline import stylize as stylize_module

    out = tmp_path / "run"
    stylize(_with_previews(run_config(mesh_file, out, iterations=2), 1), encoder=make_tiny_encoder())

    def broken(*args, **kwargs):
        raise RuntimeError("out of memory")

    monkeypatch.setattr(stylize_module, "make_outputs", broken)
    from text2mesh.pipeline.settings.stylize import OptimConfig, OutputConfig, StylizeConfig

    with pytest.raises(RuntimeError, match="out of memory"):
        stylize(StylizeConfig(resume=str(out), optimizer=OptimConfig(iterations=3),
                              output=OutputConfig(progress=False)), encoder=make_tiny_encoder(),
                given={"resume", "iterations"})
    assert RunFolder(out).read_preview_state()["state"] == "stopped" and RunFolder(out).read_preview_state()["iteration"] == 3
