"""The batch worker in this process (no Ray): encoder reuse, cancellation to a checkpoint, failures."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from tests.common import procedural
from text2mesh.io import mesh_from_arrays, save_mesh
from text2mesh.pipeline.batch_job import JobRunner
from text2mesh.pipeline.config import StylizeConfig
from text2mesh.pipeline.jobs import read_jobs

ITERATIONS = 6
QUICK = {"encoder": "demo", "anchor": [90, 15], "iterations": ITERATIONS, "views": 2, "local_augs": 1,
         "displ_augs": 1, "preview_size": 64, "turntable_frames": 0, "texture": 0}


@pytest.fixture(scope="module")
def jobs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("jobs")
    save_mesh(mesh_from_arrays(*procedural.icosphere(2)), folder / "sphere.obj")
    (folder / "broken.obj").write_text("v 0 0 0\nf 1 2 3\n")
    rows = [{"mesh": "sphere.obj", "prompt": "a red sphere", "eval_every": 3, "eval_encoder": "demo", **QUICK},
            {"mesh": "sphere.obj", "prompt": "a blue sphere", "eval_every": 3, "eval_encoder": "demo", **QUICK},
            {"mesh": "broken.obj", "prompt": "a red sphere", **QUICK}]
    path = folder / "jobs.jsonl"
    path.write_text("".join(json.dumps(row) + "\n" for row in rows))
    return read_jobs(path, StylizeConfig(), set())


def test_a_worker_keeps_its_encoders_and_reports_a_failure_in_one_line(jobs, tmp_path):
    runner = JobRunner(1, "cpu")
    red, blue, broken = (runner.run(job, str(tmp_path / job.id)) for job in jobs)
    assert red["status"] == blue["status"] == "done" and red["iterations"] == ITERATIONS
    assert red["encoder_loaded"] and not blue["encoder_loaded"]  # the guide and the judge stay loaded
    log = [json.loads(line) for line in (tmp_path / jobs[1].id / "log.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in log if "eval_similarity" in r] == [3, 6]
    assert broken["status"] == "failed" and "broken.obj" in broken["error"] and "\n" not in broken["error"]
    assert json.loads((tmp_path / jobs[2].id / "job.json").read_text()) == broken
    assert "--- failed: " in (tmp_path / jobs[2].id / "batch.log").read_text()
    again = runner.run(jobs[0], str(tmp_path / jobs[0].id))  # done: returned as it was, nothing rerun
    assert again == red


def test_a_cancelled_job_checkpoints_and_continues_to_the_uninterrupted_result(jobs, tmp_path):
    job = jobs[0]
    whole = JobRunner(1, "cpu").run(job, str(tmp_path / "whole"))
    polls = []

    def cancelled() -> bool:  # the scheduler cancels during the third iteration
        polls.append(1)
        return len(polls) >= 3

    stopped = JobRunner(1, "cpu", cancelled).run(job, str(tmp_path / "split"))
    assert stopped["status"] == "stopped" and stopped["iterations"] == 3
    assert (tmp_path / "split" / "field.pt").is_file()
    began = time.perf_counter()
    resumed = JobRunner(1, "cpu").run(job, str(tmp_path / "split"))
    second_part = time.perf_counter() - began
    assert resumed["status"] == "done" and resumed["iterations"] == ITERATIONS == whole["iterations"]
    for name in ("mesh.ply", "mesh.glb"):
        assert (tmp_path / "split" / name).read_bytes() == (tmp_path / "whole" / name).read_bytes()
    text = (tmp_path / "split" / "batch.log").read_text()
    assert "--- stopped" in text and "continuing from its checkpoint" in text
    # the report's time is the job's: both parts summed (the second one timed here, less the file reads)
    assert stopped["seconds"] > 0.1
    assert stopped["seconds"] + second_part - 0.05 <= resumed["seconds"] <= stopped["seconds"] + second_part + 0.001
    assert Path(tmp_path / "split" / "job.json").is_file()
