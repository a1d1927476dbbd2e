"""The batch worker in this process (no Ray): encoder reuse, cancellation to a checkpoint, failures."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import pytest

from tests.common import procedural
from text2mesh.encoders import load_encoder
from text2mesh.io import mesh_from_arrays, save_mesh
from text2mesh.pipeline.batch.jobs import read_jobs
from text2mesh.pipeline.batch.worker import JobRunner
from text2mesh.pipeline.settings.stylize import StylizeConfig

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
    assert broken["iterations"] == 0 and broken["final_score"] is None  # the summary's cells of a failed job
    settings = json.loads((tmp_path / jobs[0].id / "config.json").read_text())
    assert red["final_score"] == pytest.approx(settings["final_score"]["mean"])
    assert settings["output"]["progress"] is False  # a job's log gets no progress bar
    assert "--- job " in (log_text := (tmp_path / jobs[0].id / "batch.log").read_text()) and ": starting" in log_text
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
    runner = JobRunner(1, "cpu")  # made before the clock starts: the job's time does not count it
    began = time.perf_counter()
    resumed = runner.run(job, str(tmp_path / "split"))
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


def test_a_job_whose_outcome_was_lost_reports_its_saved_score(jobs, tmp_path):
    runner = JobRunner(1, "cpu")
    first = runner.run(jobs[0], str(tmp_path / "run"))
    (tmp_path / "run" / "job.json").unlink()  # the run is complete, its outcome file is gone
    again = runner.run(jobs[0], str(tmp_path / "run"))
    assert again["status"] == "done" and again["final_score"] == pytest.approx(first["final_score"])


def test_the_worker_s_encoders_are_the_ones_each_job_runs_with(jobs, tmp_path, monkeypatch):
    """Each distinct guide is loaded once and handed to the run (which then loads none); the judge is loaded
    with the job's own pretrained tag."""
    from text2mesh.pipeline.batch import worker as batch_job
    from text2mesh.pipeline.train import prepare as train_prepare

    judges = []

    def judge_loader(name, pretrained, device):
        judges.append((name, pretrained))
        return load_encoder("demo")

    monkeypatch.setattr(batch_job, "load_encoder", judge_loader)
    monkeypatch.setattr(train_prepare, "load_guide_encoder", lambda *args: pytest.fail("the run loaded its own guide"))
    runner = JobRunner(1, "cpu")
    config = jobs[0].config
    other_guide = dataclasses.replace(config, clip=dataclasses.replace(config.clip, pretrained="another tag"))
    guide, judge, loaded = runner._encoders_of(config)
    assert loaded and judges == [(config.output.eval_encoder, config.output.eval_pretrained)]
    second_guide, second_judge, loaded = runner._encoders_of(other_guide)
    assert loaded and second_guide is not guide and second_judge is judge  # a new guide, the judge kept
    assert runner.run(jobs[1], str(tmp_path / "blue"))["status"] == "done"


def test_an_unexpected_failure_is_one_line_in_the_record_and_its_traceback_in_the_log(jobs, tmp_path, monkeypatch):
    from text2mesh.pipeline.batch import worker as batch_job

    def broken_run(*args, **kwargs):
        raise RuntimeError("something no user did")

    monkeypatch.setattr(batch_job, "stylize", broken_run)
    record = JobRunner(1, "cpu").run(jobs[0], str(tmp_path / "run"))
    assert record["status"] == "failed" and record["error"] == "RuntimeError: something no user did"
    log = (tmp_path / "run" / "batch.log").read_text()
    assert "Traceback (most recent call last)" in log and "RuntimeError: something no user did" in log
