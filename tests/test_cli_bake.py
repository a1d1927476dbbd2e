"""Textured outputs from the command line: stylize --texture, bake RUN, apply --texture; their refusals."""

from __future__ import annotations

import json

import pytest
import torch
from PIL import Image

import cli
from tests.common import procedural
from tests.gltf import validate_gltf
from text2mesh.io import mesh_from_arrays, save_mesh

QUICK = ["--encoder", "demo", "--anchor", "90", "15", "--no-progress", "--preview-size", "64",
         "--turntable-frames", "0", "--iterations", "2"]
TEXTURED = ["mesh_textured.glb", "mesh_textured.obj", "mesh_textured.mtl", "texture.png", "normal.png",
            "displacement.png", "render_textured.png"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A short demo-encoder run on a sphere, with 64-texel maps."""
    root = tmp_path_factory.mktemp("bake")
    mesh = root / "sphere.obj"
    save_mesh(mesh_from_arrays(*procedural.icosphere(2)), mesh)
    out = root / "run"
    assert cli.main(["stylize", str(mesh), "a red sphere", *QUICK, "--texture", "64", "--out", str(out)]) == 0
    return mesh, out


def test_stylize_writes_the_textured_files_and_records_them(run):
    mesh, out = run
    assert all((out / name).is_file() for name in TEXTURED)
    record = json.loads((out / "config.json").read_text())["texture"]
    assert record["size"] == 64 and record["bake"] == "interpolate" and record["charts"] >= 1
    assert Image.open(out / "texture.png").size == (64, 64)
    height = Image.open(out / "displacement.png")
    assert height.mode.startswith("I;16")
    assert float(height.info["text2mesh:displacement_strength"]) == pytest.approx(record["displacement"]["strength"])
    (report,) = validate_gltf(out / "mesh_textured.glb")
    assert report["errors"] == 0, report["messages"]


def test_bake_a_finished_run_again_with_the_field(run, capsys):
    _, out = run
    assert cli.main(["bake", str(out), "--texture", "32", "--bake", "field"]) == 0
    printed = capsys.readouterr().out
    assert "32 x 32 field bake" in printed and "mesh_textured.glb" in printed
    record = json.loads((out / "config.json").read_text())["texture"]
    assert record["size"] == 32 and record["bake"] == "field"
    assert Image.open(out / "texture.png").size == (32, 32)
    for report in validate_gltf(out / "mesh_textured.glb", out / "mesh.glb"):
        assert report["errors"] == 0, report["messages"]


def test_apply_bakes_the_target(run, tmp_path):
    mesh, out = run
    target = tmp_path / "finer.ply"
    save_mesh(mesh_from_arrays(*procedural.icosphere(3)), target)
    applied = tmp_path / "applied"
    assert cli.main(["apply", str(out), str(target), "--out", str(applied), "--texture", "32"]) == 0
    assert all((applied / name).is_file() for name in TEXTURED)
    assert json.loads((applied / "apply.json").read_text())["texture"]["vertices"] > 642


@pytest.mark.parametrize("args, status, words", [
    (["--texture", "5"], 2, "16..8192"),
    (["--texture", "big"], 2, "--texture"),
    (["--texture", "0"], 1, "bakes nothing"),
    (["--bake", "paint"], 2, "--bake"),
])
def test_bad_bake_flags_are_one_line(run, capsys, args, status, words):
    _, out = run
    before = sorted(p.name for p in out.iterdir())
    if status == 2:  # argparse's own refusal
        with pytest.raises(SystemExit) as exit:
            cli.main(["bake", str(out), *args])
        assert exit.value.code == 2
    else:
        assert cli.main(["bake", str(out), *args]) == status
    err = capsys.readouterr().err.strip().splitlines()
    assert words in err[-1] and "Traceback" not in "\n".join(err)
    assert sorted(p.name for p in out.iterdir()) == before


def test_bake_of_a_folder_that_is_no_run_is_one_line(tmp_path, capsys):
    assert cli.main(["bake", str(tmp_path), "--texture", "32"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and not any(tmp_path.iterdir())


def test_bake_refuses_a_source_mesh_that_changed(run, tmp_path, capsys):
    mesh, out = run
    # The run's checkpoint, pointed at a file with one vertex moved since.
    moved = tmp_path / "moved.obj"
    vertices, faces = procedural.icosphere(2)
    vertices[0] *= 1.3
    save_mesh(mesh_from_arrays(vertices, faces), moved)
    changed = tmp_path / "run"
    changed.mkdir()
    checkpoint = torch.load(out / "field.pt", weights_only=False)
    checkpoint["config"]["mesh"] = str(moved)
    torch.save(checkpoint, changed / "field.pt")
    assert cli.main(["bake", str(changed), "--texture", "32"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no longer the mesh" in err[0]
    assert not (changed / "texture.png").exists()


def test_a_long_bake_says_what_it_is_doing(run, tmp_path):
    """The unwrap is announced (xatlas reports no progress), the field bake's chunks are counted in plain
    lines when stderr is not a terminal."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    _, out = run
    copy = tmp_path / "run"
    shutil.copytree(out, copy)
    done = subprocess.run([sys.executable, "cli.py", "bake", str(copy), "--texture", "512", "--bake", "field"],
                          cwd=Path(cli.__file__).parent, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert any(line.startswith("unwrapping 320 faces with xatlas for the 512 x 512 texture maps") for line in lines)
    chunks = [line for line in lines if line.startswith("bake: the field at every texel: ")]
    import re

    counts = [re.match(r"bake: the field at every texel: (\d+)/(\d+) chunks, [\d.]+ min left$", line) for line in chunks]
    assert chunks and all(counts), chunks
    assert counts[-1][1] == counts[-1][2] and int(counts[-1][2]) > 1, chunks


def test_a_per_vertex_run_bakes_its_colours_and_refuses_the_field_bake(run, tmp_path, capsys):
    """A --no-field run has a colour per vertex only: interpolating those into a texture works; evaluating a
    field at each texel cannot, and says why."""
    mesh, _ = run
    out = tmp_path / "per_vertex"
    assert cli.main(["stylize", str(mesh), "a red sphere", *QUICK, "--no-field", "--texture", "0", "--out",
                     str(out)]) == 0
    capsys.readouterr()
    assert cli.main(["bake", str(out), "--texture", "32", "--bake", "field"]) == 1
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "--no-field" in error[0] and not (out / "texture.png").exists()
    assert cli.main(["bake", str(out), "--texture", "32"]) == 0
    assert all((out / name).is_file() for name in TEXTURED)
