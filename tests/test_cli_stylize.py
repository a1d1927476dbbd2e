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
        "--turntable-frames", "4", "--turntable-size", "64"]


@pytest.fixture(scope="module")
def sphere(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("meshes") / "sphere.obj"
    save_mesh(mesh_from_arrays(*procedural.icosphere(3)), path)
    return path


def run_cli(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), "stylize", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def foreground(render: Path) -> np.ndarray:
    """[N, 3] float pixels of render.png that are not the white background."""
    pixels = np.asarray(Image.open(render).convert("RGB"), dtype=np.float64) / 255
    return pixels[(pixels < 0.98).any(axis=-1)]


def similarities(log: Path) -> np.ndarray:
    return np.array([json.loads(line)["similarity"] for line in log.read_text().splitlines()])


# --- bad input: one line, non-zero exit, nothing written -----------------------------------------

@pytest.mark.parametrize("args, status, names", [
    (["{mesh}", ""], 1, "prompt is empty"),
    (["{mesh}", "a red sphere", "--symmetry", "w"], 2, "--symmetry"),
    (["{mesh}", "a red sphere", "--iterations", "many"], 2, "--iterations"),
    (["{mesh}", "a red sphere", "--views", "0"], 1, "--views"),
    (["{mesh}", "a red sphere", "--image", "{tmp}/missing.png"], 1, "missing.png"),
    (["{mesh}", "a red sphere", "--encoder", "NoSuchNet"], 1, "NoSuchNet"),
    (["{tmp}/missing.obj", "a red sphere"], 1, "missing.obj"),
    (["{mesh}", "a red sphere", "--resume", "{tmp}"], 1, "--resume"),
])
def test_bad_input_one_line_nothing_written(tmp_path, sphere, capsys, args, status, names):
    out = tmp_path / "out" / "run"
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
