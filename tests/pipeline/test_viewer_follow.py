"""``view --follow`` never waits on nothing: a path no run will write is one line at once; a folder
whose run has not shown a preview yet gets a line saying what it waits for and how to stop. The one
follower the window and the web viewer share hands out each new preview once."""

import json
import os
import selectors
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from tests.common import ctrl_c_as_in_a_terminal, interrupted, procedural, reaped
from text2mesh.errors import MeshError
from text2mesh.io import mesh_from_arrays, save_mesh
from text2mesh.pipeline import viewer
from text2mesh.pipeline.run.folders import RunFolder
from text2mesh.pipeline.run.watch import set_preview_state
from text2mesh.pipeline.viewer.follow import PreviewFollower
from text2mesh.pipeline.viewer.web import WebScene

ROOT = Path(__file__).resolve().parents[2]


def _preview(folder: Path) -> None:
    sphere = mesh_from_arrays(*procedural.icosphere(2))
    save_mesh(sphere, folder / "preview.ply", np.tile(np.float32((0.9, 0.1, 0.1)), (len(sphere.vertices), 1)))
    set_preview_state(RunFolder(folder).preview, "running", iteration=5, iterations=50, similarity=0.2)


def _one_error(capsys) -> str:
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), captured.err
    assert "Traceback" not in captured.out + captured.err
    return lines[0]


@pytest.mark.timeout(60)  # before the checks these waited for ever: the timeout is the failure
def test_a_missing_or_mistyped_folder_is_one_line_at_once(tmp_path, capsys):
    import cli

    (tmp_path / "run-1").mkdir()
    assert cli.main(["view", str(tmp_path / "run-l"), "--follow"]) == 1
    line = _one_error(capsys)
    assert f"{tmp_path / 'run-l'}: no such folder" in line and "--wait-for-run" in line
    assert cli.main(["view", str(tmp_path / "run-l"), "--follow", "--web", "8888"]) == 1  # served or not
    assert "no such folder" in _one_error(capsys)
    assert cli.main(["view", str(tmp_path / "run-1"), "--wait-for-run"]) == 1
    line = _one_error(capsys)
    assert "--wait-for-run" in line and "add --follow" in line


@pytest.mark.timeout(60)
def test_a_morph_folder_or_a_folder_of_runs_is_one_line(tmp_path, capsys):
    import cli

    morph = tmp_path / "morph"
    morph.mkdir()
    (morph / "morph.json").write_text("{}")
    assert cli.main(["view", str(morph), "--follow"]) == 1
    line = _one_error(capsys)
    assert "morph folder" in line and "without --follow" in line
    batch = tmp_path / "batch"
    for job in ("job-a", "job-b"):
        (batch / job).mkdir(parents=True)
        (batch / job / "config.json").write_text(json.dumps({"prompt": "a red sphere"}))
    assert cli.main(["view", str(batch), "--follow"]) == 1
    line = _one_error(capsys)
    assert "holds run folders (job-a, job-b)" in line and f"view {batch / 'job-a'} --follow" in line


def test_the_wait_is_announced_once_and_ends_with_the_first_preview(tmp_path, capsys):
    folder = tmp_path / "run"
    folder.mkdir()
    writer = threading.Timer(0.6, _preview, args=(folder,))
    writer.start()
    try:
        viewer.wait_for_first_preview(folder, poll_s=0.05, timeout_s=30)
    finally:
        writer.cancel()
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1 and f"first preview of {folder}" in lines[0] and "Ctrl-C stops waiting" in lines[0]
    assert viewer.resolve_target(folder).mesh_path == folder / "preview.ply"


def test_what_the_wait_waits_for_is_said(tmp_path, capsys):
    viewer.check_follow(tmp_path / "soon", wait_for_run=True)  # a run about to make it: no refusal
    with pytest.raises(MeshError, match="no preview.ply or mesh.ply appeared"):
        viewer.wait_for_first_preview(tmp_path / "soon", poll_s=0.05, timeout_s=0.2)
    line = capsys.readouterr().out.strip()
    assert f"waiting for {tmp_path / 'soon'} to appear" in line and "Ctrl-C" in line
    quiet = tmp_path / "quiet"
    quiet.mkdir()
    (quiet / "config.json").write_text(json.dumps({"output": {"preview_every": 0}}))
    with pytest.raises(MeshError):
        viewer.wait_for_first_preview(quiet, poll_s=0.05, timeout_s=0.2)
    line = capsys.readouterr().out.strip()
    assert "--preview-every 0" in line and "mesh.ply" in line and "Ctrl-C" in line


@pytest.mark.slow
def test_ctrl_c_ends_the_wait_for_a_run_in_one_line(tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    process = subprocess.Popen([sys.executable, "cli.py", "view", str(folder), "--follow"], cwd=ROOT, env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=ctrl_c_as_in_a_terminal)
    selector = selectors.DefaultSelector()
    selector.register(process.stdout, selectors.EVENT_READ)
    with reaped(process):
        assert selector.select(timeout=90), "no line within 90 s"
        line = process.stdout.readline()
        assert f"waiting for the first preview of {folder}" in line and "Ctrl-C stops waiting" in line
        time.sleep(0.3)
        assert process.poll() is None  # it waits
        out, err = interrupted(process)
    assert process.returncode == 130 and err.strip() == "interrupted" and out == ""


def test_the_follower_hands_out_each_new_preview_once(tmp_path):
    """The window and the web viewer both show what this says; the preview there at the start is shown already."""
    folder = tmp_path / "run"
    folder.mkdir()
    follower = PreviewFollower(folder)
    assert follower.poll() is None  # nothing written yet
    _preview(folder)
    new = follower.poll()
    assert new.mesh_path == folder / "preview.ply" and new.state["iteration"] == 5 and not new.ended
    assert new.line == f"{folder}: iteration 5 of 50, similarity 0.2000, running"
    assert follower.poll() is None  # handed out once
    assert PreviewFollower(folder).poll() is None  # a new follower counts the current one as seen
    set_preview_state(RunFolder(folder).preview, "finished", iteration=50, iterations=50, similarity=0.3)
    final = follower.poll()
    assert final.state["iteration"] == 50 and final.ended
    set_preview_state(RunFolder(folder).preview, "stopped", iteration=20, iterations=50, similarity=0.3)
    assert follower.poll().ended


def test_a_state_without_its_mesh_is_not_taken_until_the_mesh_is_there(tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    follower = PreviewFollower(folder)
    set_preview_state(RunFolder(folder).preview, "running", iteration=5, iterations=50, similarity=None)
    assert follower.poll() is None
    (folder / "preview.json").write_text("{not json")  # a state no reader accepts: not taken either
    assert follower.poll() is None
    _preview(folder)
    assert follower.poll().line == f"{folder}: iteration 5 of 50, similarity 0.2000, running"


def test_the_web_viewer_says_a_refused_preview_once_and_shows_the_next(tmp_path, capsys):
    folder = tmp_path / "run"
    folder.mkdir()
    _preview(folder)
    scene = WebScene(viewer.resolve_target(folder), viewer.ViewOptions(follow=True))
    assert scene.follow_step() is None and scene.version == 0
    (folder / "preview.ply").write_text("ply\nnot a mesh\n")
    set_preview_state(RunFolder(folder).preview, "running", iteration=6, iterations=50, similarity=0.2)
    stop = threading.Event()
    thread = threading.Thread(target=scene.follow, args=(stop,))
    thread.start()
    printed, deadline = "", time.monotonic() + 30
    try:
        while "not shown" not in printed and time.monotonic() < deadline:
            time.sleep(0.05)  # (the thread prints while this test reads)
            printed += capsys.readouterr().out
        _preview(folder)
        while scene.version == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        stop.set()
        thread.join(timeout=30)
    printed += capsys.readouterr().out
    refused, shown = printed.strip().splitlines()  # the refusal once, not at every poll; then the next preview
    assert refused.startswith(f"{folder}: the new preview was not shown: ")
    assert shown == f"{folder}: iteration 5 of 50, similarity 0.2000, running"
    assert scene.version == 1 and "iteration 5 of 50" in json.loads(scene.state_json())["caption"]
