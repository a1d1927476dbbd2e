"""Many stylize runs at once on Ray: a local instance sized to this machine, or a cluster.

:func:`run_batch` skips the jobs whose folder says they are done, places one
:class:`~text2mesh.pipeline.batch.worker.JobRunner` per slot (a Ray actor holding ``--cpus-per-job``
CPUs and ``--gpus-per-job`` GPUs, which keeps its encoders from job to job), feeds each the next
job, and writes ``summary.csv`` and ``report.html`` at the end. SIGINT or SIGTERM cancels the
running jobs, which save a checkpoint at their next iteration, and leaves the others untouched:
rerunning the same command continues where it stopped. On a cluster, ``DIR`` must be a folder
every node sees at the same path (a shared file system).
"""

from __future__ import annotations

import csv
import io
import math
import os
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

from text2mesh.errors import ConfigError
from text2mesh.io.files import write_if_changed
from text2mesh.pipeline.batch.jobs import Job
from text2mesh.pipeline.report import write_report
from text2mesh.pipeline.run.claim import check_directory
from text2mesh.pipeline.run.folders import BatchFolder
from text2mesh.pipeline.run.logs import write_json
from text2mesh.pipeline.signals import StopRequest

__all__ = ["BatchResult", "run_batch", "write_summary"]

_SUMMARY_COLUMNS = ("id", "status", "error", "mesh", "target", "iterations", "similarity", "final_score", "seconds")
_STOP_WAIT_S = 600  # how long the stopped jobs get to save their checkpoints


@dataclass
class BatchResult:
    """What a batch did.

    Attributes:
        outcomes: job id -> its ``job.json`` record (status done, stopped, failed, or waiting).
        earlier: jobs found done before this invocation (not run again).
        interrupted: a signal stopped the batch; rerunning the command continues it.
        summary: ``DIR/summary.csv``; report: ``DIR/report.html``.
    """

    outcomes: dict[str, dict]
    earlier: int
    interrupted: bool
    summary: Path
    report: Path

    @property
    def failed(self) -> int:
        return sum(record.get("status") == "failed" for record in self.outcomes.values())


def _record(job: Job, status: str, error: str = "") -> dict:
    """What the driver knows of a job without its ``job.json``."""
    return {"id": job.id, "mesh": job.config.mesh, "target": job.target, "status": status, "error": error}


def run_batch(jobs: list[Job], out_dir, *, address: str | None = None, cpus_per_job: float = 1.0,
              gpus_per_job: float | None = None, progress=sys.stderr) -> BatchResult:
    """Run every job not done yet into ``out_dir/<job id>/``; write the summary and the report.

    Args:
        jobs: the jobs (:func:`~text2mesh.pipeline.batch.jobs.read_jobs`), with distinct ids.
        out_dir: the batch folder.
        address: None starts a local Ray instance sized to this machine; ``auto`` or ``HOST:PORT``
            joins a running cluster.
        cpus_per_job: CPUs each job holds (its torch threads).
        gpus_per_job: GPUs each job holds; None: 1 when the cluster has GPUs, else 0.
        progress: where the one-line progress goes (None: nowhere).

    Raises:
        ConfigError: an unwritable folder, resources no job fits in, an unreachable cluster.
    """
    out_dir = Path(out_dir)
    if not math.isfinite(cpus_per_job) or cpus_per_job <= 0:
        raise ConfigError(f"--cpus-per-job must be > 0, got {cpus_per_job:g}")
    if gpus_per_job is not None and (not math.isfinite(gpus_per_job) or gpus_per_job < 0):
        raise ConfigError(f"--gpus-per-job must be >= 0, got {gpus_per_job:g}")
    check_directory(out_dir)  # creates nothing: the folder is made once the jobs have somewhere to run
    batch = BatchFolder(out_dir)
    outcomes = {job.id: batch.job(job.id).read_outcome() or _record(job, "waiting") for job in jobs}
    pending = [job for job in jobs if outcomes[job.id].get("status") != "done"]
    _check_files(pending)
    earlier = len(jobs) - len(pending)
    interrupted = False
    if pending:
        if address is None:  # what a local instance will have is known before starting it
            _slots(_local_resources(), cpus_per_job, gpus_per_job, "this machine")
        interrupted = _run_on_ray(pending, batch, outcomes=outcomes, address=address, cpus_per_job=cpus_per_job,
                                  gpus_per_job=gpus_per_job, shown=_Progress(len(jobs), earlier, progress))
    elif progress is not None:
        print(f"batch: all {len(jobs)} jobs were done earlier; nothing to run", file=progress, flush=True)
    ordered = {job.id: outcomes[job.id] for job in jobs}
    summary = write_summary(batch.summary, ordered.values())
    report = write_report(out_dir, [batch.job(job.id).path for job in jobs], list(ordered.values()))
    return BatchResult(ordered, earlier, interrupted, summary, report)


def _check_files(jobs: list[Job]) -> None:
    """Refuse, before Ray starts, a job whose mesh, image or target mesh is not a file."""
    for job in jobs:
        named = [("mesh", job.config.mesh), ("image", job.config.image)]
        named += [("target_mesh", path) for path in job.config.target_meshes]
        for column, path in named:
            if path and not Path(path).is_file():
                raise ConfigError(f"{job.source}: {column} {path}: no such file; check the path")


def write_summary(path: Path, records) -> Path:
    """``summary.csv``: one row per job; rewritten only when its content changes."""
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=_SUMMARY_COLUMNS, extrasaction="ignore")
    writer.writeheader()
    for record in records:
        row = {key: record.get(key) for key in _SUMMARY_COLUMNS}
        for key in ("similarity", "final_score"):
            row[key] = "" if row[key] is None else f"{row[key]:.4f}"
        writer.writerow({key: "" if value is None else value for key, value in row.items()})
    write_if_changed(path, text.getvalue().encode("utf-8"))
    return path


class _Progress:
    """One line for the whole batch: done, running, failed, waiting and the time left."""

    def __init__(self, total: int, earlier: int, stream):
        self.total, self.earlier, self.stream = total, earlier, stream
        self.durations: list[float] = []  # seconds of the jobs this invocation ended
        self.last = ""

    def show(self, outcomes: dict, running: int, slots: int) -> None:
        if self.stream is None:
            return
        done = sum(r.get("status") == "done" for r in outcomes.values())
        failed = sum(r.get("status") == "failed" for r in outcomes.values())
        stopped = sum(r.get("status") == "stopped" for r in outcomes.values())
        waiting = self.total - done - failed - running - stopped
        if self.durations:
            per_job = sum(self.durations) / len(self.durations)
            eta = f"{per_job * math.ceil((waiting + running) / max(slots, 1)) / 60:.1f} min left"
        else:
            eta = "time left unknown until a job ends"
        line = (f"batch: {done}/{self.total} done ({self.earlier} earlier), {running} running, {failed} failed, "
                f"{max(waiting, 0)} waiting, {f'{stopped} stopped, ' if stopped else ''}{eta}")
        if line != self.last:
            terminal = self.stream.isatty()
            self.stream.write(("\r\033[K" if terminal else "") + line + ("" if terminal else "\n"))
            self.stream.flush()
            self.last = line

    def failed(self, job_id: str, error: str) -> None:
        """One line for a job that failed, with its error (on a terminal, above the progress line)."""
        if self.stream is None:
            return
        terminal = self.stream.isatty()
        self.stream.write(("\r\033[K" if terminal else "") + f"batch: job {job_id} failed: {error}\n")
        self.stream.flush()
        self.last = ""  # redraw the progress line below it

    def close(self) -> None:
        if self.stream is not None and self.stream.isatty() and self.last:
            self.stream.write("\n")


def _cancelled() -> bool:
    """Inside a worker: whether the driver cancelled the job it runs."""
    import ray  # deferred: only batch workers run this

    return ray.get_runtime_context().is_canceled()


def _local_resources() -> dict[str, float]:
    """What a local Ray instance gets: this machine's cores and CUDA devices."""
    import torch  # deferred: a batch whose jobs are all done does not need it

    gpus = torch.cuda.device_count() if torch.cuda.is_available() else 0
    return {"CPU": float(os.cpu_count() or 1), "GPU": float(gpus)}


def _start_ray(address: str | None):
    import ray  # deferred: Ray takes a second to import and only a batch needs it

    # a private instance reports nothing to Ray's usage statistics unless the user turned them on
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    options = {"include_dashboard": False, "log_to_driver": False, "logging_level": "ERROR"}
    try:
        if address is None:  # a private local instance, sized to this machine
            local = _local_resources()
            ray.init(address="local", num_cpus=int(local["CPU"]), num_gpus=int(local["GPU"]), **options)
        else:
            ray.init(address=address, **options)
    except (ConnectionError, RuntimeError, ValueError) as error:
        where = "a local Ray instance" if address is None else f"the Ray cluster at {address}"
        message = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise ConfigError(f"could not start {where} ({message}); check --address, or start one with 'ray start "
                          f"--head'") from None
    return ray


def _slots(resources: dict, cpus_per_job: float, gpus_per_job: float | None,
           where: str = "the Ray cluster") -> tuple[int, float]:
    """How many jobs run at once on ``resources`` (Ray's CPU and GPU counts), and the GPUs per job."""
    cpus, gpus = float(resources.get("CPU", 0)), float(resources.get("GPU", 0))
    if gpus_per_job is None:
        gpus_per_job = 1.0 if gpus > 0 else 0.0
    if cpus_per_job > cpus or gpus_per_job > gpus:
        raise ConfigError(f"a job needs {cpus_per_job:g} CPUs and {gpus_per_job:g} GPUs but {where} has "
                          f"{cpus:g} CPUs and {gpus:g} GPUs; lower --cpus-per-job / --gpus-per-job")
    slots = math.floor(cpus / cpus_per_job + 1e-9)
    if gpus_per_job > 0:
        slots = min(slots, math.floor(gpus / gpus_per_job + 1e-9))
    return max(slots, 1), gpus_per_job


def _run_on_ray(pending: list[Job], batch: BatchFolder, *, outcomes: dict, address, cpus_per_job, gpus_per_job,
                shown: _Progress) -> bool:
    """Run ``pending`` on Ray, updating ``outcomes``; returns whether a signal interrupted it."""
    ray = _start_ray(address)
    from ray.exceptions import RayActorError, RayTaskError, TaskCancelledError  # deferred with ray

    # deferred: the worker's side imports the whole run (torch, torchvision, Open3D), which a batch
    # whose jobs are all done never needs
    from text2mesh.pipeline.batch.worker import JobRunner

    try:
        slots, gpus_per_job = _slots(ray.cluster_resources(), cpus_per_job, gpus_per_job)
        batch.path.mkdir(parents=True, exist_ok=True)
        runner = ray.remote(num_cpus=cpus_per_job, num_gpus=gpus_per_job)(JobRunner)
        device = "cuda" if gpus_per_job > 0 else "cpu"

        def start_worker():
            return runner.remote(max(1, int(cpus_per_job)), device, _cancelled)

        queue = deque(pending)
        idle = [start_worker() for _ in range(min(slots, len(pending)))]
        running: dict = {}
        stop_deadline = None
        with StopRequest() as interrupt:
            while queue or running:
                if interrupt.signal is not None and stop_deadline is None:
                    queue.clear()  # jobs not started stay as they are
                    for ref in running:
                        ray.cancel(ref)
                    stop_deadline = time.monotonic() + _STOP_WAIT_S
                while idle and queue:
                    job = queue.popleft()
                    worker = idle.pop()
                    running[worker.run.remote(job, str(batch.job(job.id)))] = (worker, job)
                    outcomes[job.id] = {**outcomes[job.id], "status": "running"}
                shown.show(outcomes, len(running), slots)
                if stop_deadline is not None and time.monotonic() > stop_deadline:
                    break
                ready, _ = ray.wait(list(running), num_returns=1, timeout=0.5)
                for ref in ready:
                    worker, job = running.pop(ref)
                    try:
                        record = ray.get(ref)
                    except TaskCancelledError:  # the job saved its checkpoint and wrote its outcome
                        record = batch.job(job.id).read_outcome() or _record(job, "stopped")
                    except RayActorError as error:  # the worker process died (killed, out of memory)
                        record = _record(job, "failed", f"the worker running it died ({_first_line(error)})")
                        write_json(batch.job(job.id).job, record)
                        worker = start_worker()
                    except RayTaskError as error:
                        record = _record(job, "failed", _first_line(error))
                    outcomes[job.id] = record
                    if record.get("status") == "failed":
                        shown.failed(job.id, str(record.get("error") or "no reason recorded"))
                    if record.get("status") in ("done", "failed") and record.get("seconds") is not None:
                        shown.durations.append(float(record["seconds"]))
                    idle.append(worker)
                shown.show(outcomes, len(running), slots)
        for job_id, record in outcomes.items():
            if record.get("status") == "running":
                outcomes[job_id] = {**record, "status": "stopped"}
        return interrupt.signal is not None
    finally:
        shown.close()
        ray.shutdown()


def _first_line(error: BaseException) -> str:
    lines = [line for line in str(error).splitlines() if line.strip()]
    return lines[-1].strip() if lines else type(error).__name__
