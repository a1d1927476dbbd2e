"""``cli.py evaluate``: score run folders and batch folders, report each run that cannot be scored."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

from text2mesh.errors import Text2MeshError
from text2mesh.pipeline.evaluate import evaluate_runs, judge_note, write_metrics_table
from text2mesh.pipeline.jobs import expand_batch_folders, read_outcome
from text2mesh.pipeline.report import write_report

__all__ = ["evaluate_command"]


def evaluate_command(paths: list[str], load_judge: Callable[[], object], *, its_threshold: float,
                     out: str | None = None, up: str | None = None) -> int:
    """Score every run of ``paths`` (run folders, or batch folders for their finished jobs) with the
    encoder ``load_judge()`` returns (loaded once there is something to score).

    Prints a line per scored run on stdout, a ``skipped RUN: why`` line per run it cannot score and
    its progress on stderr; with ``out``, writes ``out/metrics.csv`` and ``out/report.html``.

    Returns:
        The exit status: 0, or 1 when a run was skipped.

    Raises:
        Text2MeshError: nothing to score.
    """
    runs = expand_batch_folders(paths)
    if not runs:
        raise Text2MeshError(f"{', '.join(paths)}: no finished runs to evaluate")
    encoder = load_judge()
    results, skipped = evaluate_runs(runs, encoder, its_threshold=its_threshold, up=up,
                                     progress=lambda line: print(line, file=sys.stderr, flush=True))
    for metrics in results:
        its = "no eval_similarity logged" if metrics.its is None else f"ITS {metrics.its}"
        print(f"{metrics.run}: MES {metrics.mes:.2f}, {its}")
    for run, why in skipped.items():
        print(f"skipped {run}: {why}", file=sys.stderr)
    note = judge_note(encoder)
    if note:
        print(f"note: {note}")
    if out and results:
        print(f"table: {write_metrics_table(Path(out) / 'metrics.csv', results)}, "
              f"page: {write_report(out, runs, [read_outcome(run) for run in runs], note=note)}")
    if not results:
        raise Text2MeshError(f"none of the {len(runs)} runs could be scored (see the lines above)")
    return 1 if skipped else 0
