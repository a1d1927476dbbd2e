"""One worker of a batch: runs jobs one after another, keeping the encoders it has loaded.

The worker is a plain class; the batch driver (:mod:`text2mesh.pipeline.batch.driver`) places one per
slot on Ray. A job writes its usual stylize run folder, plus ``job.json`` (its outcome, which the
driver reads to skip finished jobs) and ``batch.log`` (its messages and warnings). A job whose folder
holds a checkpoint continues from it; a finished one is not touched.
"""

from __future__ import annotations

import logging
import os
import socket
import time
import traceback
import warnings
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path

import torch

from text2mesh.encoders import load_encoder
from text2mesh.errors import Text2MeshError
from text2mesh.pipeline.batch.jobs import Job, with_batch_settings
from text2mesh.pipeline.run.folders import RunFolder
from text2mesh.pipeline.run.logs import write_json
from text2mesh.pipeline.settings.stylize import OutputConfig, StylizeConfig
from text2mesh.pipeline.stylize import stylize
from text2mesh.pipeline.train.prepare import guide_encoder_key, load_guide_encoder

__all__ = ["JobRunner"]

_KEPT_ENCODERS = 2  # a worker alternating between two encoders keeps both


def _one_line(error: BaseException) -> str:
    if isinstance(error, Text2MeshError):
        return str(error).splitlines()[0] if str(error) else type(error).__name__
    if isinstance(error, (MemoryError, torch.cuda.OutOfMemoryError)):
        return ("out of memory; give the job fewer --views, a smaller --render-size or --max-faces, or more memory "
                "(--gpus-per-job, --cpus-per-job)")
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0]}" if text else type(error).__name__


def _saved_final_score(folder: RunFolder) -> float | None:
    record = folder.read_record_or_none()
    score = ((record.final_score if record is not None else None) or {}).get("mean")
    return float(score) if isinstance(score, (int, float)) else None


@contextmanager
def _job_log(path: Path):
    """The package's messages and warnings go into the job's ``batch.log`` while it runs."""
    handler = logging.FileHandler(path, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(message)s"))
    package = logging.getLogger("text2mesh")
    package.setLevel(logging.INFO)
    package.addHandler(handler)

    def show(message, category, filename, lineno, file=None, line=None):
        handler.stream.write(f"warning: {message}\n")

    with warnings.catch_warnings():
        warnings.simplefilter("default")
        warnings.showwarning = show
        try:
            yield handler.stream
        finally:
            package.removeHandler(handler)
            handler.close()


class JobRunner:
    """Runs batch jobs in this process.

    Args:
        threads: torch CPU threads (the job's CPUs).
        device: torch device of the jobs (``cpu`` or ``cuda``: the GPU the scheduler gave this worker).
        cancelled: polled between iterations; True stops the current job with a checkpoint.
    """

    def __init__(self, threads: int, device: str, cancelled: Callable[[], bool] | None = None):
        torch.set_num_threads(max(1, threads))
        self._device = device
        self._cancelled = cancelled
        self._encoders: dict[tuple, object] = {}

    def _cached(self, key: tuple, load) -> tuple[object, bool]:
        """The encoder ``key`` names, and whether it had to be loaded (``load()``) for this job."""
        if key in self._encoders:
            return self._encoders[key], False
        encoder = load()
        while len(self._encoders) >= _KEPT_ENCODERS:
            self._encoders.pop(next(iter(self._encoders)))
        self._encoders[key] = encoder
        return encoder, True

    def _encoders_of(self, config: StylizeConfig) -> tuple[object, object, bool]:
        """The job's guiding encoder, its evaluation encoder (None without --eval-every), whether one was loaded."""
        device = torch.device(self._device)
        guide, loaded = self._cached(guide_encoder_key(config, device), lambda: load_guide_encoder(config, device))
        judge = None
        if config.output.eval_every:
            out = config.output
            judge, judge_loaded = self._cached(
                ("judge", out.eval_encoder, out.eval_pretrained, str(device)),
                lambda: load_encoder(out.eval_encoder, out.eval_pretrained, device=device))
            loaded = loaded or judge_loaded
        return guide, judge, loaded

    def run(self, job: Job, run_dir: str) -> dict:
        """Run (or continue) ``job`` in ``run_dir``; returns its outcome, also written to ``job.json``.

        The outcome's ``status`` is ``done``, ``stopped`` (cancelled: a checkpoint was saved) or
        ``failed`` (with a one-line ``error``; the traceback of an unexpected one is in ``batch.log``).
        """
        folder = RunFolder(run_dir)
        earlier = folder.read_outcome() or {}
        if earlier.get("status") == "done":
            return earlier
        folder.path.mkdir(parents=True, exist_ok=True)
        began = time.perf_counter()
        record = {"id": job.id, "mesh": job.config.mesh, "target": job.target, "status": "failed", "error": "",
                  "iterations": 0, "similarity": None, "final_score": None,
                  "worker": f"{socket.gethostname()}:{os.getpid()}",
                  "encoder_loaded": False}
        with _job_log(folder.job_log) as log:
            resuming = folder.checkpoint.is_file()
            how = "continuing from its checkpoint" if resuming else "starting"
            log.write(f"--- job {job.id} ({job.source}): {how}\n")
            try:
                encoder, judge, record["encoder_loaded"] = self._encoders_of(job.config)
                if resuming:
                    config = StylizeConfig(resume=str(folder), device=self._device, output=OutputConfig(progress=False))
                    given = {"resume", "device", "progress"}
                else:
                    config, given = with_batch_settings(job, folder.path, self._device), set(job.given)
                result = stylize(config, encoder=encoder, judge=judge, given=given, stop=self._cancelled)
                record.update(status="done" if result.completed else "stopped", iterations=result.iterations,
                              similarity=result.similarity)
                if result.final_score is not None:
                    record["final_score"] = result.final_score.mean
                elif result.already_complete:
                    record["final_score"] = _saved_final_score(folder)
            except Exception as error:  # one job's failure, whatever it is, must not stop the others
                record["error"] = _one_line(error)
                if not isinstance(error, Text2MeshError):
                    log.write(traceback.format_exc())
            record["seconds"] = round(float(earlier.get("seconds") or 0) + time.perf_counter() - began, 3)
            log.write(f"--- {record['status']}{': ' + record['error'] if record['error'] else ''}\n")
        write_json(folder.job, record)
        return record
