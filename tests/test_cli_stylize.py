"""`cli.py stylize` end to end: the real command line, the built-in demo encoder, real files.

The demo encoder knows colour words and patterns, so the results can be checked by pixel
statistics of the renders, independently of any encoder.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import cli
from tests.common import procedural
from text2mesh.io import mesh_from_arrays, save_mesh

ROOT = Path(__file__).resolve().parents[1]
# Short runs at the demo encoder's resolution; the paper's schedule is 1500 iterations.
FAST = ["--encoder", "demo", "--anchor", "90", "15", "--no-progress", "--preview-size", "128",
        "--turntable-frames", "4", "--turntable-size", "64", "--texture", "0"]


@pytest.fixture(scope="module")
def sphere(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("meshes") / "sphere.obj"
    save_mesh(mesh_from_arrays(*procedural.icosphere(3)), path)
    return path


# One torch thread: the demo encoder's small ops gain nothing from a second one, and on a busy
# 2-core machine a second OpenMP thread makes them many times slower.
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


def run_cli(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), "stylize", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout, env=ENV)


def foreground(render: Path) -> np.ndarray:
    """[N, 3] float pixels of render.png that are not the white background."""
    pixels = np.asarray(Image.open(render).convert("RGB"), dtype=np.float64) / 255
    return pixels[(pixels < 0.98).any(axis=-1)]


def similarities(log: Path) -> np.ndarray:
    return np.array([json.loads(line)["similarity"] for line in log.read_text().splitlines()])


# --- bad input: one line, non-zero exit, nothing written -----------------------------------------

@pytest.mark.parametrize("args, status, names", [
    (["{mesh}", ""], 1, "PROMPT is empty"),
    (["{mesh}", "a red sphere", "--symmetry", "w"], 2, "--symmetry"),
    (["{mesh}", "a red sphere", "--iterations", "many"], 2, "--iterations"),
    (["{mesh}", "a red sphere", "--views", "0"], 1, "--views"),
    (["{mesh}", "a red sphere", "--image", "{tmp}/missing.png"], 1, "missing.png"),
    (["{mesh}", "a red sphere", "--encoder", "NoSuchNet"], 1, "NoSuchNet"),
    (["{tmp}/missing.obj", "a red sphere"], 1, "missing.obj"),
    (["{mesh}", "a red sphere", "--target-mesh", "{tmp}/missing.ply"], 1, "missing.ply"),
    (["{mesh}", "--target-mesh", "{tmp}/notes.txt"], 1, "notes.txt"),
    (["{mesh}", "--target-mesh"], 2, "--target-mesh"),
    (["{mesh}"], 1, "no target: give a PROMPT, --image FILE, --target-mesh FILE and/or --region NAME PROMPT"),
    (["{mesh}", "a red sphere", "--resume", "{tmp}"], 1, "--resume"),
    (["{mesh}", "a red sphere", "--max-faces", "10"], 1, "raise it with --max-faces"),
    (["{mesh}", "a red sphere", "--max-faces", "0"], 1, "--max-faces must be a positive integer"),
    (["{mesh}", "a red sphere", "--view-sigma", "10", "20", "30"], 1, "--view-sigma takes one or two"),
    (["{mesh}", "a red sphere", "--view-sigma", "nan"], 1, "--view-sigma"),
    (["{mesh}", "a red sphere", "--background", "1", "1", "2"], 1, "--background takes three numbers in [0, 1]"),
    (["{mesh}", "a red sphere", "--crop-scale", "0"], 1, "--crop-scale must be a fraction"),
    (["{mesh}", "a red sphere", "--displ-crop-scale", "1.5"], 1, "--displ-crop-scale must be a fraction"),
    (["{mesh}", "a red sphere", "--local-augs", "-1"], 1, "--local-augs must be an integer >= 0"),
    (["{mesh}", "a red sphere", "--augs", "0"], 1, "--augs must be a positive integer"),
    (["{mesh}", "a red sphere", "--sigma", "nan"], 1, "--sigma must be a positive number"),
    (["{mesh}", "--preset", "teapot"], 1, "--preset 'teapot' is not a preset"),
    (["{mesh}", "made of wicker"], 1, "the demo encoder knows none of its words"),
    (["{mesh}", "a red sphere", "--geometry-prompt", "cobblestone"], 1, "--geometry-prompt 'cobblestone'"),
    (["{mesh}", "a red sphere", "--iterations", "0"], 1, "--iterations must be a positive integer"),
    (["{mesh}", "a red sphere", "--lr", "nan"], 1, "--lr must be a positive number, got nan"),
    (["{mesh}", "a red sphere", "--lr", "inf"], 1, "--lr must be a positive number, got inf"),
    (["{mesh}", "a red sphere", "--lr-decay", "nan"], 1, "--lr-decay"),
])
def test_bad_input_one_line_nothing_written(tmp_path, sphere, capsys, args, status, names):
    out = tmp_path / "out" / "run"
    (tmp_path / "notes.txt").write_text("not a mesh")
    argv = ["stylize", *FAST, *(a.format(mesh=sphere, tmp=tmp_path) for a in args), "--out", str(out)]
    try:
        code = cli.main(argv)
    except SystemExit as exit_:  # argparse rejects unknown values itself
        code = exit_.code
    captured = capsys.readouterr()
    assert code == status
    last = captured.err.strip().splitlines()[-1]
    assert "error" in last and names in last and "Traceback" not in captured.err
    assert captured.out == ""
    assert not (tmp_path / "out").exists()


def test_unknown_demo_words_are_one_warning_line(tmp_path, sphere, capsys):
    out = tmp_path / "wicker"
    code = cli.main(["stylize", str(sphere), "a vase made of wicker", *FAST, "--iterations", "1",
                     "--turntable-frames", "0", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 0 and (out / "mesh.ply").exists()
    warnings = [line for line in err.splitlines() if line.startswith("warning: ")]
    words = [line for line in warnings if "wicker" in line]
    assert len(words) == 1 and "'made', 'of', 'wicker'" in words[0] and "Traceback" not in err
    # the others: one iteration shows no style (said first, before any work), the small sphere is coarse,
    # and one iteration is short for the progressive ramp, each said once with the flag that fixes it
    others = [line for line in warnings if line not in words]
    assert len(others) == 3
    assert others[0].startswith("warning: --iterations 1 at --lr 0.0005 is too short to show a style")
    assert err.splitlines()[0] == others[0] and others[0].endswith("give --iterations 70 or more")
    assert "coarse for a style field" in others[1] and "--subdivide 2 " in others[1]
    assert others[2].startswith("warning: --iterations 1 is short for the progressive encoding: by its end it "
                                "has opened 0 of its 256 frequencies") and "--no-progressive" in others[2]


@pytest.mark.parametrize("ramp", [[], ["--no-progressive"]], ids=["progressive", "no-progressive"])
def test_a_short_run_and_emulated_precision_are_said_before_any_work(tmp_path, ramp):
    """40 iterations at the default rate show no style, and bf16/fp16 on a CPU without their instructions
    run several times slower: each is one warning line before the mesh or the encoder is even read."""
    from text2mesh.encoders.precision import speed_warning
    from text2mesh.pipeline.settings.stylize import OptimConfig, StylizeConfig, short_run_warning

    missing = tmp_path / "missing.obj"  # the run stops at its first step of work, after what is said up front
    result = run_cli(missing, "a red sphere", "--encoder", "demo", "--iterations", "40", "--precision", "bf16",
                     "--device", "cpu", "--out", tmp_path / "out", *ramp)
    lines = result.stderr.splitlines()
    short = short_run_warning(StylizeConfig(optimizer=OptimConfig(iterations=40)))
    speed = speed_warning("bf16", "cpu", "demo")  # None on a CPU with bf16 instructions: nothing to say there
    assert lines[:2 if speed else 1] == [f"warning: {short}"] + ([f"warning: {speed}"] if speed else [])
    assert result.returncode == 1 and "missing.obj" in lines[-1] and not (tmp_path / "out").exists()
    assert "about 70 iterations" in short and (speed is None or "--precision auto picks" in speed)


@pytest.mark.slow
def test_console_says_what_happens_and_logs_plain_progress_lines(tmp_path, sphere):
    args = [a for a in FAST if a != "--no-progress"]
    result = run_cli(sphere, "a red sphere", "--out", tmp_path / "run", "--iterations", "2", *args)
    assert result.returncode == 0, result.stderr
    lines = result.stderr.splitlines()
    assert lines[0].startswith("warning: --iterations 2 at --lr 0.0005 is too short to show a style")
    assert lines[1] == "loading the encoder demo"
    assert "anchor: azimuth 90.0, elevation 15.0 (given)" in lines
    assert [line for line in lines if line.startswith("stylize: ")][-1].startswith("stylize: 2/2 iterations")
    assert "\r" not in result.stderr  # not a terminal: no progress bar redraws


def test_overwrite_leaves_exactly_the_files_of_a_fresh_run(tmp_path, sphere, capsys):
    """An earlier run's evaluate scores (metrics.json) stayed beside the new run; its preview and textured
    copy, which the new run does not make, must go too."""
    out, fresh = tmp_path / "run", tmp_path / "fresh"
    quick = [str(sphere), "a red sphere", *FAST, "--iterations", "1", "--turntable-frames", "0"]
    assert cli.main(["stylize", *quick, "--texture", "16", "--preview-every", "1", "--out", str(out)]) == 0
    assert cli.main(["evaluate", str(out), "--encoder", "demo"]) == 0
    assert {"metrics.json", "mesh_textured.glb", "config.json"} <= {p.name for p in out.iterdir()}
    again = [*quick, "--preview-every", "0", "--seed", "1"]
    assert cli.main(["stylize", *again, "--out", str(out), "--overwrite"]) == 0
    assert cli.main(["stylize", *again, "--out", str(fresh)]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in fresh.iterdir())
    assert not (out / "metrics.json").exists()


def test_list_presets(capsys):
    assert cli.main(["stylize", "--list-presets"]) == 0
    listing = capsys.readouterr().out
    assert listing.count(": \"") == 9 and "ninja: \"a 3D rendering of a ninja in unreal engine\"" in listing
    assert "--no-progressive" in listing and "--standardize" in listing and "--background 0 0 0" in listing


@pytest.mark.slow
def test_unreadable_image_and_unwritable_output_in_a_real_process(tmp_path, sphere):
    garbage = tmp_path / "target.png"
    garbage.write_bytes(b"this is not a png")
    result = run_cli(sphere, "a red sphere", "--image", garbage, "--out", tmp_path / "out", *FAST)
    assert result.returncode == 1 and result.stdout == ""
    assert result.stderr.count("\n") == 1 and result.stderr.startswith("error: ") and "target.png" in result.stderr
    blocker = tmp_path / "file"
    blocker.write_text("")
    result = run_cli(sphere, "a red sphere", "--out", blocker / "run", *FAST)
    assert result.returncode == 1 and result.stderr.count("\n") == 1 and "--out" in result.stderr
    assert not (tmp_path / "out").exists()


# --- the demo encoder through the real CLI ------------------------------------------------------

# Stripes take longer to form than a colour. The check runs the reference recipe without its
# progressive encoding: the ramp's length follows the run's (tau = 2K/T), so at T = 400 the last
# frequency opens at step 328 (at the default 1500, at step 88) and the sphere turns yellow (seed 0:
# blue 0.00, yellow 0.97). With --no-progressive, seed 0 gives blue 0.32 and yellow 0.37.
RED_ITERATIONS, STRIPES_ITERATIONS, SHORT_ITERATIONS = 60, 400, 6
STRIPES_RECIPE = ["--no-progressive"]


def final_pixels(out: Path) -> np.ndarray:
    """[N, 3] foreground pixels of 8 renders around the saved mesh.ply (the project's rasterizer)."""
    import torch

    from text2mesh.io import load_mesh
    from text2mesh.pipeline.render.cameras import look_at_cameras
    from text2mesh.pipeline.render.shading import render

    mesh = load_mesh(out / "mesh.ply")
    assert mesh.colors is not None
    azimuth = np.radians(90) + np.linspace(0, 2 * np.pi, 8, endpoint=False)
    cameras = look_at_cameras(torch.tensor(azimuth, dtype=torch.float32), np.radians(15.0))
    result = render(torch.as_tensor(mesh.vertices), torch.as_tensor(mesh.faces), cameras, 64,
                    torch.as_tensor(mesh.colors))
    return result.image[result.mask].numpy()


def hue_saturation(pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hue in degrees [0, 360) and saturation (max - min) / max of RGB pixels [N, 3]."""
    top, bottom = pixels.max(-1), pixels.min(-1)
    spread = np.maximum(top - bottom, 1e-6)
    r, g, b = pixels.T
    hue = np.where(top == r, ((g - b) / spread) % 6, np.where(top == g, (b - r) / spread + 2, (r - g) / spread + 4))
    return hue * 60, (top - bottom) / np.maximum(top, 1e-6)


def test_hue_of_prototypes():
    hue, saturation = hue_saturation(np.array([[0.9, 0.1, 0.1], [0.9, 0.85, 0.1], [0.1, 0.2, 0.9], [0.5, 0.5, 0.5]]))
    assert hue[0] < 10 and 50 < hue[1] < 65 and 220 < hue[2] < 240 and saturation[3] == 0


@pytest.mark.slow
@pytest.mark.acceptance  # measured at 60 iterations: red leads by 0.654 (against 0.25), similarity rises 0.32 (0.05)
def test_red_sphere_turns_red_and_similarity_rises(tmp_path, sphere):
    out = tmp_path / "red"
    result = run_cli(sphere, "a red sphere", "--out", out, "--iterations", RED_ITERATIONS, *FAST)
    assert result.returncode == 0, result.stderr
    assert f"python cli.py view {out}" in result.stdout
    mean = final_pixels(out).mean(0)
    assert mean[0] - max(mean[1], mean[2]) > 0.25, mean
    sims = similarities(out / "log.jsonl")
    assert len(sims) == RED_ITERATIONS and sims[-10:].mean() > sims[:10].mean() + 0.05
    settings = json.loads((out / "config.json").read_text())
    assert settings["clip"]["encoder"] == "demo" and settings["views"]["anchor"] == [90.0, 15.0]


@pytest.mark.slow
@pytest.mark.acceptance  # measured (seed 0): blue 0.32, yellow 0.37 of the pixels, against 0.2 each
def test_blue_and_yellow_stripes_give_two_colour_clusters(tmp_path, sphere):
    out = tmp_path / "stripes"
    result = run_cli(sphere, "a blue and yellow striped sphere", "--out", out, "--iterations", STRIPES_ITERATIONS,
                     *STRIPES_RECIPE, *FAST, timeout=480)
    assert result.returncode == 0, result.stderr
    hue, saturation = hue_saturation(final_pixels(out))
    coloured = saturation > 0.3
    blue = (coloured & (hue > 190) & (hue < 260)).mean()
    yellow = (coloured & (hue > 35) & (hue < 75)).mean()
    assert blue >= 0.2 and yellow >= 0.2, (blue, yellow)


@pytest.mark.slow
def test_same_seed_identical_and_resume_after_sigterm_equals_uninterrupted(tmp_path, sphere):
    args = [sphere, "a red sphere", "--iterations", SHORT_ITERATIONS, "--seed", "3", *FAST]
    first, second = tmp_path / "first", tmp_path / "second"
    assert run_cli(*args, "--out", first).returncode == 0
    assert run_cli(*args, "--out", second).returncode == 0
    for name in ("mesh.ply", "mesh.obj", "mesh.glb"):
        assert (first / name).read_bytes() == (second / name).read_bytes()

    stopped = tmp_path / "stopped"
    process = subprocess.Popen([sys.executable, str(ROOT / "cli.py"), "stylize", *map(str, args), "--out", str(stopped)],
                               cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    log = stopped / "log.jsonl"
    deadline = time.monotonic() + 180
    while not (log.exists() and len(log.read_text().splitlines()) >= 2) and process.poll() is None:
        assert time.monotonic() < deadline, "the run did not start"
        time.sleep(0.05)
    process.send_signal(signal.SIGTERM)  # (SIGINT is covered in-process)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert "--resume" in err and (stopped / "field.pt").exists() and (stopped / "mesh.ply").exists()
    done = len(log.read_text().splitlines())
    assert 2 <= done < SHORT_ITERATIONS
    resumed = run_cli("--resume", stopped, "--no-progress")
    assert resumed.returncode == 0, resumed.stderr
    for name in ("mesh.ply", "mesh.obj", "mesh.glb"):
        assert (stopped / name).read_bytes() == (first / name).read_bytes()
    assert len(log.read_text().splitlines()) == SHORT_ITERATIONS
    again = run_cli("--resume", stopped, "--no-progress")  # finished: nothing is redone, and it says how to extend
    assert again.returncode == 0 and "is complete (6 iterations)" in again.stdout and "--iterations N" in again.stdout


# A mesh target with vertex colours drives the gray source (0.5, 0.5, 0.5) toward them within a few
# iterations. Acceptance check of the demo encoder's weights; measured at 20 iterations, colour only,
# seed 0: red target (0.85, 0.1, 0.1) -> mean vertex colour (0.99, 0.01, 0.02), its channel leads by
# 0.97; blue target (0.1, 0.2, 0.85) -> (0.02, 0.56, 0.97), leads by 0.41 (the demo encoder's blue
# is lighter). The check asks for a lead of 0.3 with the target's weakest channel also the weakest.
MESH_TARGET_ITERATIONS = 20


@pytest.mark.slow
@pytest.mark.acceptance
@pytest.mark.parametrize("colour", [(0.85, 0.1, 0.1), (0.1, 0.2, 0.85)], ids=["red", "blue"])
def test_a_coloured_target_mesh_turns_the_gray_source_its_colour(tmp_path, sphere, colour):
    from text2mesh.io import load_mesh

    vertices, faces = procedural.icosphere(3)
    target = tmp_path / "target.ply"
    save_mesh(mesh_from_arrays(vertices, faces, colors=np.tile([colour], (len(vertices), 1))), target)
    out = tmp_path / "out"
    result = run_cli(sphere, "--target-mesh", target, "--out", out, "--iterations", MESH_TARGET_ITERATIONS,
                     "--color-only", "--no-progressive", *FAST)
    assert result.returncode == 0, result.stderr
    assert f"final score (8 views, no augmentation): mesh: {target}" in result.stdout
    mean = load_mesh(out / "mesh.ply").colors.mean(axis=0)
    strongest, weakest = int(np.argmax(colour)), int(np.argmin(colour))
    lead = mean[strongest] - max(mean[c] for c in range(3) if c != strongest)
    assert lead > 0.3 and int(np.argmin(mean)) == weakest, mean
