"""The add-on's parts that need no Blender: the command lines it runs, the run folder's names it reads, its
child process (progress, SIGINT, the error line), its preview reader, and the zip the CLI writes."""

import ast
import json
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from text2mesh.apps import addon_zip
from text2mesh.apps.blender_addon import runner
from text2mesh.io.writers import write_ply
from text2mesh.pipeline.run.folders import RunFolder

ROOT = Path(__file__).resolve().parents[2]


def test_the_addon_reads_the_run_folder_by_the_names_the_cli_writes():
    # the add-on cannot import the package (no torch in Blender), so it names the files itself: here they agree
    folder = RunFolder(Path("/r"))
    assert runner.RECORD == folder.record_file.name and runner.CHECKPOINT == folder.checkpoint.name
    assert runner.TEXTURED == folder.textured.glb.name
    assert (runner.PREVIEW, runner.PREVIEW_MESH) == (folder.preview.state.name, folder.preview.mesh.name)


def _command(**fields) -> list[str]:
    return runner.stylize_command("/bin/text2mesh", runner.Request(**fields), Path("/runs/a"))


def test_the_command_line_of_a_request():
    command = _command(prompt="a wooden sphere", iterations=3, encoder="demo", seed=4, texture=64, material="pbr",
                       regions=[("Red paint", "red spotted")], extra="--turntable-frames 0 --anchor '0' 20")
    assert command == ["/bin/text2mesh", "stylize", "/runs/a/input.obj", "a wooden sphere", "--out", "/runs/a",
                       "--up", "y", "--encoder", "demo", "--seed", "4", "--texture", "64", "--material", "pbr",
                       "--iterations", "3", "--region", "material:Red paint", "red spotted",
                       "--turntable-frames", "0", "--anchor", "0", "20"]
    assert "--iterations" not in _command(prompt="x")  # 0: the CLI's own count, or the preset's


def test_the_prompt_goes_to_the_cli_unless_a_preset_or_the_regions_stand_in_for_it():
    assert _command(prompt="")[3] == ""  # so that the CLI says what is missing, in its own words
    assert _command(prompt="", preset="candle")[3] == "--out"
    assert _command(prompt=" ", regions=[("A", "red")], regions_cover_all=True)[3] == "--out"
    # every face in a region: the prompt would style nothing, and the CLI refuses it, so it stays out
    assert _command(prompt="a vase", regions=[("A", "red")], regions_cover_all=True)[3] == "--out"
    assert _command(prompt="a vase", preset="candle")[3] == "a vase"
    assert _command(prompt="", regions=[("A", "red")])[3] == ""
    assert runner.resume_command("t", Path("/r")) == ["t", "stylize", "--resume", "/r"]


def test_unparseable_extra_flags_and_a_missing_executable_are_one_line_errors(tmp_path, monkeypatch):
    with pytest.raises(runner.RunError, match="^text2mesh: the extra flags do not parse: No closing quotation$"):
        _command(prompt="x", extra="--views '3")
    with pytest.raises(runner.RunError, match="not a program: /no/such/text2mesh$"):
        runner.find_executable("/no/such/text2mesh")
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(runner.RunError, match="no text2mesh command on PATH"):
        runner.find_executable("")
    script = tmp_path / "text2mesh"
    script.write_text("#!/bin/sh\n")
    script.chmod(0o755)
    assert runner.find_executable("") == str(script)


def test_a_folder_is_resumable_when_its_run_started_and_made_no_textured_copy(tmp_path):
    assert not runner.resumable("") and not runner.resumable(str(tmp_path))
    (tmp_path / runner.RECORD).write_text("{}")
    (tmp_path / runner.CHECKPOINT).write_bytes(b"")
    assert runner.resumable(str(tmp_path))
    (tmp_path / runner.TEXTURED).write_bytes(b"")
    assert not runner.resumable(str(tmp_path))


def test_the_status_line_shows_the_preview_once_there_is_one(tmp_path):
    assert runner.describe(None, "") == "text2mesh: starting"
    assert runner.describe(None, "loading the encoder demo") == "text2mesh: loading the encoder demo"
    (tmp_path / runner.PREVIEW).write_text(json.dumps({"iteration": 7, "iterations": 20, "similarity": 0.25,
                                                       "state": "training"}))
    assert runner.describe(runner.read_progress(tmp_path), "x") == "text2mesh: 7/20 iterations, similarity 0.2500"


CHILD = r'''
import signal, sys, time
def stop(*_):
    print("saving the checkpoint", file=sys.stderr, flush=True)
    sys.exit(130)
signal.signal(signal.SIGINT, stop)
print("loading", file=sys.stderr, flush=True)
if sys.argv[1] == "fail":
    print("error: PROMPT is empty", file=sys.stderr)
    print("", file=sys.stderr)
    sys.exit(1)
time.sleep(60)
'''


def test_a_run_stops_on_sigint_as_ctrl_c_stops_the_cli(tmp_path):
    run = runner.Run([sys.executable, "-c", CHILD, "sleep"], tmp_path)
    deadline = time.monotonic() + 30
    while not run.lines and time.monotonic() < deadline:  # its handler is set once it has printed
        time.sleep(0.05)
    run.cancel()
    assert run.wait(every=0.05) == runner.INTERRUPTED
    assert list(run.lines) == ["loading", "saving the checkpoint"]


def test_a_failed_run_gives_the_clis_error_line(tmp_path):
    run = runner.Run([sys.executable, "-c", CHILD, "fail"], tmp_path)
    shown = []
    assert run.wait(on_status=shown.append, every=0.05) == 1
    assert run.error() == "error: PROMPT is empty"
    assert all(line.startswith("text2mesh: ") for line in shown)
    with pytest.raises(runner.RunError, match="^text2mesh: cannot start /no/such: "):
        runner.Run(["/no/such"], tmp_path)


def test_the_preview_reader_reads_the_clis_ply(tmp_path):
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float32)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    colors = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], dtype=np.float32)
    path = tmp_path / "preview.ply"
    for material in (None, {"roughness": np.full(4, 0.5), "metallic": np.zeros(4)}):
        path.write_bytes(write_ply(vertices, faces, colors, material))
        positions, triangles, read_colors = runner.read_ply(path)
        np.testing.assert_array_equal(positions, vertices)
        np.testing.assert_array_equal(triangles, faces)
        np.testing.assert_allclose(read_colors, colors)
    path.write_bytes(write_ply(vertices, faces, None))
    assert runner.read_ply(path)[2] is None


def test_the_cli_writes_the_addon_zip_with_every_module_under_its_module_name(tmp_path):
    out = tmp_path / "sub" / "addon.zip"
    done = subprocess.run([sys.executable, "cli.py", "blender-addon", "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and done.stdout.startswith(f"wrote {out}: install it in Blender"), done.stderr
    names = zipfile.ZipFile(out).namelist()
    modules = sorted(p.name for p in addon_zip.SOURCE.glob("*.py"))
    assert names == [f"text2mesh_blender/{name}" for name in modules]
    assert {"__init__.py", "operator.py", "panel.py", "properties.py", "runner.py", "scene_io.py"} <= set(modules)
    init = ast.parse(zipfile.ZipFile(out).read("text2mesh_blender/__init__.py"))
    (info,) = [n.value for n in init.body if isinstance(n, ast.Assign) and n.targets[0].id == "bl_info"]
    assert ast.literal_eval(info)["blender"] == (3, 4, 0)
    again = addon_zip.write_addon_zip(tmp_path / "again.zip")
    assert again.read_bytes() == out.read_bytes()  # the same sources, the same bytes
    refused = subprocess.run([sys.executable, "cli.py", "blender-addon", "--out", str(tmp_path / "a.txt")], cwd=ROOT,
                             capture_output=True, text=True, timeout=60)
    assert refused.returncode == 1 and refused.stderr.splitlines() == [
        f"error: --out {tmp_path / 'a.txt'}: Blender installs an add-on from a .zip file; name it FILE.zip"]
    assert not (tmp_path / "a.txt").exists()


def test_nothing_in_the_addon_imports_text2mesh():
    # Blender's Python has no torch: the add-on must stand on bpy, numpy and the standard library
    for path in addon_zip.SOURCE.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                assert not any(a.name.split(".")[0] == "text2mesh" for a in node.names), path
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                assert node.module.split(".")[0] != "text2mesh", path
