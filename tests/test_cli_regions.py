"""`stylize --region NAME PROMPT` end to end: a procedural mesh of three OBJ groups and the demo encoder."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import cli
from bench.regions import band_leads
from tests.test_cli_stylize import ENV, FAST, ROOT
from text2mesh.io import load_mesh, procedural

# left: its own red prompt; right: blue; the middle band has no region: the global PROMPT, green
REGIONS = ["--region", "left", "a red sphere", "--region", "right", "a blue sphere"]
ITERATIONS = 60


@pytest.fixture(scope="module")
def bands(tmp_path_factory) -> tuple[Path, np.ndarray]:
    vertices, faces, labels, names = procedural.banded_sphere()
    path = tmp_path_factory.mktemp("meshes") / "bands.obj"
    path.write_text(procedural.parts_obj(vertices, faces, labels, names))
    return path, np.sort(labels)  # the file lists the faces group by group


def _stylize(*args, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), "stylize", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout, env=ENV)


@pytest.mark.slow
@pytest.mark.acceptance  # measured (seed 0, 60 iterations): leads left 1.00, middle 0.34, right 0.77; against 0.5, 0.15, 0.4
def test_each_band_takes_its_own_prompt_and_the_rest_the_global_one(tmp_path, bands):
    path, labels = bands
    out = tmp_path / "run"
    done = _stylize(path, "a green sphere", *REGIONS, *FAST, "--no-progressive", "--iterations", ITERATIONS,
                    "--out", out)
    assert done.returncode == 0, done.stderr
    leads = band_leads(out / "mesh.ply", labels)
    assert leads["left"] > 0.5 and leads["right"] > 0.4 and leads["middle"] > 0.15, leads
    record = json.loads((out / "config.json").read_text())
    assert record["regions"] == [["left", "a red sphere"], ["right", "a blue sphere"]]
    described = record["resolved"]["regions"]
    assert [r["name"] for r in described] == ["left", "right"] and [r["faces"] for r in described] == [
        int((labels == 0).sum()), int((labels == 2).sum())]
    facing = [np.cos(np.radians(r["anchor"][1])) * np.cos(np.radians(r["anchor"][0])) for r in described]
    assert facing[0] < 0 < facing[1]  # each cap's anchor looks at it from its own side (azimuth 0 is on +x)
    assert set(record["final_score"]["regions"]) == {"left", "right"}
    assert "region left" in done.stdout and "text: a green sphere" in done.stdout
    last = json.loads((out / "log.jsonl").read_text().splitlines()[-1])
    assert last["sim_regions"].keys() == {"left", "right"}
    # the style field's geometry stays whole at the borders: one vertex list, one displacement each
    styled, source = load_mesh(out / "mesh.ply", frame=None), load_mesh(path, frame=None)
    assert np.array_equal(styled.faces, source.faces)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory, bands) -> tuple[Path, subprocess.CompletedProcess]:
    """A two-iteration run whose regions overlap: the left band and a file naming some of its faces."""
    path, labels = bands
    folder = tmp_path_factory.mktemp("short")
    (folder / "faces.txt").write_text(" ".join(map(str, np.flatnonzero(labels == 0)[:10])) + "\n")
    out = folder / "run"
    done = _stylize(path, "a green sphere", "--region", "left", "a red sphere", "--region", f"@{folder / 'faces.txt'}",
                    "a blue sphere", *FAST, "--iterations", 2, "--out", out)
    return out, done


def test_overlapping_regions_say_which_wins_and_the_run_goes_on(short_run):
    out, done = short_run
    assert done.returncode == 0, done.stderr
    assert "--region left and --region @" in done.stderr and "share 10 faces" in done.stderr
    assert "(the later region wins)" in done.stderr
    record = json.loads((out / "config.json").read_text())
    assert [r["faces"] for r in record["resolved"]["regions"]][1] == 10


def test_evaluate_reports_each_region(short_run, capsys):
    out, _ = short_run
    assert cli.main(["evaluate", str(out), "--encoder", "demo"]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    assert "region left MES" in line and "region @" in line
    metrics = json.loads((out / "metrics.json").read_text())
    assert len(metrics["regions"]) == 2 and len(metrics["per_view"]) == 24
    scores = [*metrics["regions"].values()]
    assert metrics["mes"] != pytest.approx(scores[0])  # the overall score averages the global and region MES


def test_apply_and_the_field_bake_refuse_a_run_with_region_branches(short_run, bands, tmp_path, capsys):
    out, _ = short_run
    assert cli.main(["apply", str(out), str(bands[0]), "--out", str(tmp_path / "applied")]) == 1
    assert "styled its regions with one branch each" in capsys.readouterr().err
    assert not (tmp_path / "applied").exists()
    assert cli.main(["bake", str(out), "--texture", "64", "--bake", "field"]) == 1
    err = capsys.readouterr().err
    assert "use --bake interpolate" in err and len(err.strip().splitlines()) == 1
    assert not (out / "texture.png").exists()


@pytest.mark.parametrize("args, names", [
    (["--region", "seat", "a red sphere"], "--region seat: {mesh} has no part of that name; its parts are "
                                           "group:left, group:middle, group:right"),
    (["a green sphere", "--region", "rest", "a red sphere"], "PROMPT and --region rest both style the faces"),
    (["--region", "left", "a wicker basket"], "--region left 'a wicker basket': the demo encoder knows none"),
    (["--region", "left", ""], "--region left has an empty PROMPT"),
    (["--region", "left", "a red sphere", "--region", "left", "a blue sphere"], "--region left is given 2 times"),
    (["a sphere", "--region", "left", "a red sphere", "--region", "middle", "a green sphere", "--region", "right",
      "a blue sphere"], "the regions cover every face, so PROMPT"),
    (["--region", "left", "a red sphere", "--bake", "field"], "--bake field samples the style field between"),
    (["--region", "@{tmp}/missing.txt", "a red sphere"], "missing.txt: cannot be read"),
])
def test_bad_regions_one_line_nothing_written(tmp_path, bands, capsys, args, names):
    out = tmp_path / "out" / "run"
    mesh = str(bands[0])
    argv = ["stylize", mesh, *(a.format(tmp=tmp_path) for a in args), *FAST, "--out", str(out)]
    code = cli.main(argv)
    captured = capsys.readouterr()
    assert code == 1
    last = captured.err.strip().splitlines()[-1]
    assert "error" in last and names.format(mesh=mesh) in last and "Traceback" not in captured.err
    assert not (tmp_path / "out").exists()


def test_region_rest_is_the_global_prompt(tmp_path, bands):
    out = tmp_path / "run"
    done = _stylize(bands[0], "--region", "rest", "a green sphere", "--region", "left", "a red sphere", *FAST,
                    "--iterations", 1, "--out", out)
    assert done.returncode == 0, done.stderr
    record = json.loads((out / "config.json").read_text())
    assert record["prompt"] == "a green sphere" and record["regions"] == [["left", "a red sphere"]]


def test_regions_compose_with_a_preset_and_a_geometry_prompt_and_resume(tmp_path, bands):
    out = tmp_path / "run"
    done = _stylize(bands[0], "a green sphere", "--preset", "vase", "--geometry-prompt", "a bumpy sphere",
                    "--region", "left", "a red sphere", *FAST, "--iterations", 1, "--out", out)
    assert done.returncode == 0, done.stderr
    record = json.loads((out / "config.json").read_text())
    assert record["preset"] == "vase" and record["optimizer"]["seed"] == 131  # the preset's settings hold
    assert record["geometry_prompt"] == "a bumpy sphere" and record["regions"] == [["left", "a red sphere"]]
    extended = _stylize("--resume", out, "--iterations", 2, "--no-progress")
    assert extended.returncode == 0, extended.stderr
    assert len((out / "log.jsonl").read_text().splitlines()) == 2
    changed = _stylize("--resume", out, "--region", "left", "a blue sphere", "--iterations", 3, "--no-progress")
    assert changed.returncode == 1 and "--resume keeps the run's settings: --region" in changed.stderr


def test_an_index_file_is_recorded_absolutely_and_checked_on_resume_and_evaluate(tmp_path, bands, monkeypatch,
                                                                                  capsys):
    path, labels = bands
    work = tmp_path / "work"
    work.mkdir()
    faces = work / "faces.txt"
    faces.write_text(" ".join(map(str, np.flatnonzero(labels == 0)[:40])) + "\n")
    out = tmp_path / "run"
    first = subprocess.run([sys.executable, str(ROOT / "cli.py"), "stylize", str(path), "a green sphere",
                            "--region", "@faces.txt", "a red sphere", *FAST, "--iterations", "1", "--out", str(out)],
                           cwd=work, capture_output=True, text=True, timeout=600, env=ENV)
    assert first.returncode == 0, first.stderr
    assert "searching the anchor view of --region" in first.stderr
    record = json.loads((out / "config.json").read_text())
    assert record["regions"] == [[f"@{faces}", "a red sphere"]]  # absolute: a resume from anywhere finds it
    assert set(record["resolved"]["inputs"]) == {str(faces)}
    anchor = record["resolved"]["regions"][0]["anchor"]
    assert len(record["resolved"]["regions"][0]["faces_sha256"]) == 64
    # from another directory, the run continues with the faces and the anchor it recorded
    resumed = _stylize("--resume", out, "--iterations", 2, "--no-progress")
    assert resumed.returncode == 0, resumed.stderr
    assert "searching the anchor view of --region" not in resumed.stderr
    assert json.loads((out / "config.json").read_text())["resolved"]["regions"][0]["anchor"] == anchor
    # an edited index file is refused in one line, by resume and by evaluate, and changes nothing
    faces.write_text(" ".join(map(str, np.flatnonzero(labels == 0)[:30])) + "\n")
    kept = (out / "config.json").read_bytes()
    changed = _stylize("--resume", out, "--iterations", 3, "--no-progress")
    assert changed.returncode == 1 and "Traceback" not in changed.stderr
    assert changed.stderr.strip().splitlines()[-1] == (
        f"error: --resume {out}: --region @{faces} ({faces}) changed since the run read it (its bytes differ); "
        f"restore it, or start a new run")
    assert (out / "config.json").read_bytes() == kept
    monkeypatch.chdir(tmp_path)
    assert cli.main(["evaluate", str(out), "--encoder", "demo"]) == 1
    assert f"--region @{faces} ({faces}) changed since the run read it" in capsys.readouterr().err
    assert not (out / "metrics.json").exists()


def test_each_region_of_a_pbr_run_learns_its_own_material(tmp_path, bands):
    import torch

    from text2mesh.io.files import load_vertex_material
    from text2mesh.pipeline.run.folders import load_field

    path, _ = bands
    out = tmp_path / "pbr"
    done = _stylize(path, "a green sphere", *REGIONS, *FAST, "--iterations", 3, "--material", "pbr", "--out", out)
    assert done.returncode == 0, done.stderr
    _, record, model = load_field(out)
    assert record.config.network.material == "pbr" and len(model.region_color_branches) == 2
    for branch in [model.color_branch, *model.region_color_branches]:
        last = branch[-1]
        assert last.out_features == 5
        assert torch.count_nonzero(last.weight[3:]) > 0, "a region's roughness and metallic never trained"
    mesh = load_mesh(out / "mesh.ply", frame=None)
    roughness, metallic = load_vertex_material(out / "mesh.ply", mesh)
    assert 0 < roughness.min() and roughness.max() < 1 and 0 < metallic.min() and metallic.max() < 1
