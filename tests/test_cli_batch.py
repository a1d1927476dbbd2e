"""`cli.py batch` end to end: real processes, a real local Ray instance, the demo encoder, real signals.

The batches run in subprocesses (as a user runs them) so that SIGINT and SIGTERM reach a real
driver. The reference batch runs once per module; the interrupted one is compared with it.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import re
import shutil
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
ITERATIONS = 16
# Short jobs: 2 views and one draw of each augmentation, about 0.2 s an iteration on this machine.
SETTINGS = ["--encoder", "demo", "--anchor", "90", "15", "--iterations", str(ITERATIONS), "--views", "2",
            "--local-augs", "1", "--displ-augs", "1", "--preview-size", "128", "--turntable-frames", "0", "--texture", "0"]
GOOD = [("a red sphere", 0), ("a blue sphere", 1), ("a green sphere", 2)]
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def meshes(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("meshes")
    save_mesh(mesh_from_arrays(*procedural.icosphere(2)), folder / "sphere.obj")
    (folder / "broken.obj").write_text("v 0 0 0\nf 1 2 3\n")
    return folder


def jobs_file(folder: Path, with_broken: bool) -> Path:
    rows = [{"mesh": "sphere.obj", "prompt": prompt, "seed": seed} for prompt, seed in GOOD]
    if with_broken:
        rows.insert(1, {"mesh": "broken.obj", "prompt": "a red sphere"})
    path = folder / ("jobs_broken.jsonl" if with_broken else "jobs.jsonl")
    path.write_text("".join(json.dumps(row) + "\n" for row in rows))
    return path


def batch_command(jobs: Path, out: Path) -> list[str]:
    return [sys.executable, str(ROOT / "cli.py"), "batch", str(jobs), "--out", str(out), *SETTINGS]


def run_batch(jobs: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run(batch_command(jobs, out), cwd=ROOT, capture_output=True, text=True, timeout=600, env=ENV)


def summary(out: Path) -> list[dict]:
    with open(out / "summary.csv", newline="") as stream:
        return list(csv.DictReader(stream))


def snapshot(folder: Path) -> dict[str, tuple[int, str]]:
    return {str(p.relative_to(folder)): (p.stat().st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(meshes, tmp_path_factory) -> Path:
    """An uninterrupted batch of the three good jobs."""
    out = tmp_path_factory.mktemp("reference") / "batch"
    result = run_batch(jobs_file(meshes, with_broken=False), out)
    assert result.returncode == 0, result.stderr
    return out


@pytest.mark.slow
def test_a_batch_runs_every_job_and_reuses_each_workers_encoder(reference):
    rows = summary(reference)
    assert [row["status"] for row in rows] == ["done"] * 3 and all(row["error"] == "" for row in rows)
    assert [row["target"] for row in rows] == [prompt for prompt, _ in GOOD]
    outcomes = []
    for row in rows:
        run = reference / row["id"]
        assert (run / "mesh.ply").is_file() and (run / "render.png").is_file() and (run / "batch.log").is_file()
        assert len((run / "log.jsonl").read_text().splitlines()) == ITERATIONS
        outcomes.append(json.loads((run / "job.json").read_text()))
        assert json.loads((run / "config.json").read_text())["optimizer"]["seed"] == dict(GOOD)[row["target"]]
    # one-CPU jobs get a slot per core of the local Ray instance: each worker loaded the demo encoder
    # once, and with fewer slots than jobs (2 cores here) a worker that ran two jobs loaded it once
    slots = int(os.cpu_count() or 1)
    workers = {outcome["worker"] for outcome in outcomes}
    assert sum(outcome["encoder_loaded"] for outcome in outcomes) == len(workers) <= min(slots, len(outcomes))
    if slots < len(outcomes):
        assert len(workers) < len(outcomes)


@pytest.mark.slow
def test_a_second_invocation_does_nothing_and_changes_nothing(reference, meshes):
    before = snapshot(reference)
    result = run_batch(jobs_file(meshes, with_broken=False), reference)
    assert result.returncode == 0, result.stderr
    assert "all 3 jobs were done earlier; nothing to run" in result.stderr  # Ray is not even started
    assert snapshot(reference) == before


def wait_for(predicate, process: subprocess.Popen, what: str, limit: float = 300) -> None:
    deadline = time.monotonic() + limit
    while not predicate():
        assert process.poll() is None, f"the batch ended before {what}: {process.communicate()}"
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def logged(out: Path) -> dict[str, int]:
    return {log.parent.name: len(log.read_text().splitlines()) for log in out.glob("*/log.jsonl")}


@pytest.mark.slow
def test_an_interrupted_batch_continues_to_the_uninterrupted_result(reference, meshes, tmp_path):
    """Ctrl-C to the driver (SIGTERM takes the same path: tests/pipeline/test_signals.py).

    Each job waits before its third iteration until the driver cancels it (tests/batch_gate), so
    no job can finish before the stop arrives, however fast the machine.
    """
    jobs, out = jobs_file(meshes, with_broken=True), tmp_path / "batch"
    gated = {**ENV, "PYTHONPATH": os.pathsep.join([str(ROOT / "tests" / "batch_gate"), ENV.get("PYTHONPATH", "")])}
    process = subprocess.Popen(batch_command(jobs, out), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               text=True, env=gated)
    wait_for(lambda: any(n >= 2 for n in logged(out).values()), process, "a job trained two iterations")
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=600)
    assert process.returncode == 130, err
    assert "rerun the same command to continue" in err
    outcomes = [json.loads(p.read_text()) for p in out.glob("*/job.json")]
    stopped = [o for o in outcomes if o["status"] == "stopped"]
    assert stopped, err
    for outcome in stopped:  # each stopped job saved a checkpoint of the iterations it had done
        run = out / outcome["id"]
        # none got past the gate before its 3rd iteration: a job stops after 1, 2 or 3 of the 16
        assert (run / "field.pt").is_file() and 0 < outcome["iterations"] <= 3
        assert outcome["iterations"] == len((run / "log.jsonl").read_text().splitlines())
    if int(os.cpu_count() or 1) < 4:  # fewer slots than jobs: the jobs not started yet were left alone
        assert len(outcomes) < 4
    result = run_batch(jobs, out)
    assert result.returncode == 1, result.stderr  # the exit status counts the failed jobs
    rows = {row["id"]: row for row in summary(out)}
    broken = [row for row in rows.values() if row["mesh"].endswith("broken.obj")]
    assert len(rows) == 4 and len(broken) == 1
    assert broken[0]["status"] == "failed" and "broken.obj" in broken[0]["error"] and "\n" not in broken[0]["error"]
    assert f"batch: job {broken[0]['id']} failed: {broken[0]['error']}" in result.stderr.splitlines()
    for job in (row["id"] for row in summary(reference)):
        assert rows[job]["status"] == "done"
        for name in ("mesh.ply", "mesh.obj", "mesh.glb"):  # CPU, same seeds: byte for byte
            assert (out / job / name).read_bytes() == (reference / job / name).read_bytes(), (job, name)
        log = (out / job / "log.jsonl").read_text().splitlines()
        assert len(log) == ITERATIONS
        if job in {o["id"] for o in stopped}:
            assert "continuing from its checkpoint" in (out / job / "batch.log").read_text()
    page = (out / "report.html").read_text()
    assert page.count("<figure") == 4 and "no render" in page and "3 done, 1 failed" in page


def chromium(*args: str, cwd: Path, profile: Path) -> subprocess.CompletedProcess:
    command = [shutil.which("chromium") or "chromium", "--headless", "--no-sandbox", "--disable-gpu",
               "--hide-scrollbars", "--force-device-scale-factor=1", "--window-size=1000,900",
               "--virtual-time-budget=15000", f"--user-data-dir={profile}", *args]
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_the_report_page_shows_every_run_in_headless_chromium(reference, tmp_path):
    assert shutil.which("chromium"), "chromium is missing: make setup installs it (apt-get install -y chromium)"
    page = (reference / "report.html").as_uri()
    dom = chromium("--dump-dom", page, cwd=tmp_path, profile=tmp_path / "profile")
    assert dom.returncode == 0, dom.stderr
    assert 'data-ready="1"' in dom.stdout
    shot = tmp_path / "report.png"
    taken = chromium(f"--screenshot={shot}", page, cwd=tmp_path, profile=tmp_path / "profile")
    assert taken.returncode == 0 and shot.is_file(), taken.stderr
    screen = np.asarray(Image.open(shot).convert("RGB"), dtype=np.float64) / 255
    images = re.findall(r'<img src="([^"]+)"[^>]*data-loaded="1"[^>]*data-box="(\d+),(\d+),(\d+),(\d+)"', dom.stdout)
    assert len(images) == 3, dom.stdout
    for src, *box in images:
        x, y, w, h = map(int, box)
        render = Image.open(reference / src).convert("RGB").resize((w, h), Image.BILINEAR)
        expected = np.asarray(render, dtype=np.float64) / 255
        shown = screen[y:y + h, x:x + w]
        assert shown.shape == expected.shape, (src, box, screen.shape)
        # the run's own render is at its place on the screenshot, not a blank or another tile
        assert np.abs(shown - expected).mean() < 0.03, src
        assert np.abs(shown - expected).mean() < 0.2 * np.abs(shown - shown.mean(axis=(0, 1))).mean(), src
    # sorted as the address asks, both ways (distinct similarities: at least one order differs from the page's)
    rows = summary(reference)
    assert len({row["similarity"] for row in rows}) == 3
    for suffix, sign in (("#similarity", 1), ("#similarity-desc", -1)):
        sorted_dom = chromium("--dump-dom", page + suffix, cwd=tmp_path, profile=tmp_path / "profile")
        order = re.findall(r'<figure class="run [a-z]+" data-id="([^"]+)"', sorted_dom.stdout)
        assert order == [row["id"] for row in sorted(rows, key=lambda row: sign * float(row["similarity"]))], suffix


def test_bad_batch_input_is_one_line_and_starts_nothing(tmp_path, capsys, meshes):
    out = tmp_path / "batch"
    bad = tmp_path / "jobs.csv"
    bad.write_text("mesh,prompt,colour\nsphere.obj,a red sphere,red\n")
    missing = tmp_path / "missing.csv"
    missing.write_text(f"mesh,prompt\n{meshes / 'sphere.obj'},a red sphere\n{tmp_path / 'gone.obj'},a red sphere\n")
    cases = [
        ([str(missing), "--out", str(out)], f"missing.csv line 3: mesh {tmp_path / 'gone.obj'}: no such file"),
        ([str(bad), "--out", str(out)], "jobs.csv line 1: unknown column 'colour'"),
        ([str(tmp_path / "none.yaml"), "--out", str(out)], "no such jobs file"),
        (["--out", str(out)], "give a jobs file"),
        (["--from-folder", str(meshes), "--out", str(out)], "--from-folder needs --prompts"),
        ([str(jobs_file(meshes, False)), "--seeds", "1", "--out", str(out)], "--prompts and --seeds go with"),
        ([str(jobs_file(meshes, False)), "--cpus-per-job", "0", "--out", str(out)], "--cpus-per-job must be > 0"),
        ([str(jobs_file(meshes, False)), "--cpus-per-job", "4096", "--out", str(out)],
         "a job needs 4096 CPUs and"),
    ]
    for args, message in cases:
        assert cli.main(["batch", *args, *SETTINGS]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and message in err[0], err
    assert not out.exists()
