"""`stylize --eval-every` and `cli.py evaluate` from the command line, with the demo encoder as judge."""

from __future__ import annotations

import csv
import json

import pytest

import cli
from tests.common import procedural
from text2mesh.io import mesh_from_arrays, save_mesh

QUICK = ["--encoder", "demo", "--anchor", "90", "15", "--no-progress", "--preview-size", "64",
         "--turntable-frames", "0", "--texture", "0", "--iterations", "4"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("evaluate")
    mesh = root / "sphere.obj"
    save_mesh(mesh_from_arrays(*procedural.icosphere(2)), mesh)
    out = root / "run"
    assert cli.main(["stylize", str(mesh), "a red sphere", *QUICK, "--eval-every", "2", "--eval-encoder", "demo",
                     "--out", str(out)]) == 0
    return out


def test_eval_every_logs_the_judges_similarity(run):
    records = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    logged = {r["iteration"]: r.get("eval_similarity") for r in records}
    assert logged[1] is None and logged[3] is None
    assert all(isinstance(logged[i], float) and -1 <= logged[i] <= 1 for i in (2, 4))


def test_evaluate_prints_writes_and_tabulates(run, tmp_path, capsys):
    table = tmp_path / "table"
    assert cli.main(["evaluate", str(run), "--encoder", "demo", "--its-threshold", "-1", "--out", str(table)]) == 0
    printed = capsys.readouterr().out
    metrics = json.loads((run / "metrics.json").read_text())
    assert f"MES {metrics['mes']:.2f}, ITS 2" in printed  # any similarity beats -1: the first evaluation
    rows = list(csv.DictReader((table / "metrics.csv").open()))
    assert rows[0]["run"] == str(run) and rows[-1]["mesh"] == "all"
    # The last logged evaluation and MES score the same result (the exported mesh, read back).
    last = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()][-1]["eval_similarity"]
    assert metrics["mes"] == pytest.approx(100 * last, abs=2.0)


@pytest.mark.parametrize("args, words, status", [
    (["--its-threshold", "2"], "--its-threshold", 2),  # argparse reads it (before torch is imported)
    (["--encoder", "no-such-model"], "no-such-model", 1),
])
def test_bad_evaluate_flags_are_one_line(run, capsys, args, words, status):
    try:
        assert cli.main(["evaluate", str(run), *args]) == status
    except SystemExit as exit_:
        assert exit_.code == status
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and words in err[0]


def test_eval_every_needs_a_prompt(tmp_path, capsys):
    mesh = tmp_path / "sphere.obj"
    save_mesh(mesh_from_arrays(*procedural.icosphere(1)), mesh)
    image = tmp_path / "red.png"
    from PIL import Image

    Image.new("RGB", (16, 16), (200, 0, 0)).save(image)
    code = cli.main(["stylize", str(mesh), "--image", str(image), *QUICK, "--eval-every", "2", "--out",
                     str(tmp_path / "out")])
    assert code == 1 and "--eval-every" in capsys.readouterr().err and not (tmp_path / "out").exists()


def test_a_batch_folder_stands_for_its_finished_jobs(run, tmp_path, capsys):
    import shutil

    batch = tmp_path / "batch"
    shutil.copytree(run, batch / "sphere-a-red-sphere-1")
    (batch / "sphere-broken-2").mkdir()
    (batch / "sphere-broken-2" / "job.json").write_text(json.dumps({"status": "failed", "error": "broken"}))
    (batch / "summary.csv").write_text("id,status,error\nsphere-a-red-sphere-1,done,\nsphere-broken-2,failed,broken\n")
    assert cli.main(["evaluate", str(batch), "--encoder", "demo", "--out", str(batch)]) == 0
    printed = capsys.readouterr().out
    assert f"{batch / 'sphere-a-red-sphere-1'}: MES" in printed and "sphere-broken-2" not in printed
    rows = list(csv.DictReader((batch / "metrics.csv").open()))
    assert [r["run"] for r in rows] == [str(batch / "sphere-a-red-sphere-1"), "mean", "mean"]
    page = (batch / "report.html").read_text()
    assert page.count("<figure") == 1 and 'src="sphere-a-red-sphere-1/render.png"' in page
    (batch / "summary.csv").write_text("id,status,error\nsphere-broken-2,failed,broken\n")
    assert cli.main(["evaluate", str(batch), "--encoder", "demo"]) == 1
    assert "no finished runs to evaluate" in capsys.readouterr().err


def test_a_missing_judge_is_refused_first_and_names_its_flag(tmp_path, capsys, monkeypatch):
    from text2mesh.pipeline.train import prepare as train_prepare

    def never(*args, **kwargs):
        raise AssertionError("the mesh or the guide encoder was loaded before the judge was checked")

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr(train_prepare, "load_mesh", never)
    monkeypatch.setattr(train_prepare, "load_guide_encoder", never)
    mesh = tmp_path / "sphere.obj"
    save_mesh(mesh_from_arrays(*procedural.icosphere(1)), mesh)
    status = cli.main(["stylize", str(mesh), "a red sphere", *QUICK, "--eval-every", "2", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 1 and err[1:] == ["loading the evaluation encoder ViT-B-32", err[-1]], err
    assert err[0].startswith("warning: --iterations 4 at --lr 0.0005 is too short to show a style")  # said up front
    assert err[-1].startswith("error: CLIP weights for ViT-B-32 (laion400m_e31)")
    assert err[-1].endswith("--eval-encoder demo") and "--clip-weights" not in err[-1]
    assert not (tmp_path / "o").exists()


def test_evaluate_scores_what_it_can_and_names_each_run_it_cannot(run, tmp_path, capsys):
    import shutil

    image_only = tmp_path / "image-only"  # a run without a text prompt
    shutil.copytree(run, image_only)
    settings = json.loads((image_only / "config.json").read_text())
    (image_only / "config.json").write_text(json.dumps({**settings, "prompt": None}))
    unfinished = tmp_path / "unfinished"  # stopped before its outputs: no final score yet
    shutil.copytree(run, unfinished)
    (unfinished / "config.json").write_text(json.dumps({k: v for k, v in settings.items() if k != "final_score"}))
    table = tmp_path / "table"
    (tmp_path / "empty").mkdir()  # a folder, but not a run
    status = cli.main(["evaluate", str(image_only), str(run), str(unfinished), str(tmp_path / "empty"),
                       "--encoder", "demo", "--out", str(table)])
    captured = capsys.readouterr()
    assert status == 1  # something was skipped
    skipped = [line for line in captured.err.splitlines() if line.startswith("skipped ")]
    assert len(skipped) == 3
    assert f"skipped {image_only}: " in skipped[0] and "no text prompt" in skipped[0]
    assert f"skipped {unfinished}: " in skipped[1] and "is not finished" in skipped[1] and "--resume" in skipped[1]
    assert "is not a finished stylize run" in skipped[2]
    assert [line for line in captured.err.splitlines() if line.startswith("evaluate: ")][0] == f"evaluate: 1/4 {image_only}"
    rows = list(csv.DictReader((table / "metrics.csv").open()))
    assert [row["run"] for row in rows if row["run"] != "mean"] == [str(run)]  # the table of the rest
    note = "the judge is the built-in demo encoder, not CLIP"
    assert f"note: {note}" in captured.out and note in (table / "report.html").read_text()


def test_evaluate_with_nothing_to_score_is_an_error(run, tmp_path, capsys):
    assert cli.main(["evaluate", str(tmp_path), "--encoder", "demo"]) == 1
    err = capsys.readouterr().err
    assert "skipped " in err and "error: none of the 1 runs could be scored" in err


def test_a_path_that_does_not_exist_is_one_line_before_anything_is_scored(run, tmp_path):
    """It was judged after the encoder loaded, as a run that "is not a finished stylize run"."""
    import subprocess
    import sys
    from pathlib import Path

    missing, typo = tmp_path / "missing", tmp_path / "rnu"
    done = subprocess.run([sys.executable, "cli.py", "evaluate", str(run), str(missing), str(typo), "--encoder", "demo"],
                          cwd=Path(cli.__file__).parent, capture_output=True, text=True, timeout=300)
    assert done.returncode == 1 and done.stdout == ""
    assert done.stderr.splitlines() == [f"error: {missing}, {typo}: no such folders; give stylize output folders or "
                                        f"batch folders"]  # and nothing else: no run was scored
