"""The run folder's JSON files: settings and records as indented JSON, the per-iteration log as JSON
lines, and its plot. Every file is written atomically.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np

from text2mesh.io.files import atomic_write

__all__ = ["write_json", "read_json_object", "write_log", "read_log", "plot_log"]


def write_json(path: str | os.PathLike, data) -> None:
    """Write ``data`` as indented JSON, atomically."""
    with atomic_write(path, "w") as stream:
        json.dump(data, stream, indent=2, sort_keys=True)
        stream.write("\n")


def read_json_object(path: str | os.PathLike) -> dict | None:
    """The JSON object in ``path``; None when it is missing, unreadable or not an object."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def write_log(path: str | os.PathLike, records: list[dict]) -> None:
    """Write one JSON object per line, atomically."""
    with atomic_write(path, "w") as stream:
        for record in records:
            stream.write(json.dumps(record, sort_keys=True) + "\n")


def read_log(path: str | os.PathLike) -> list[dict]:
    """The records of a log.jsonl file (a torn last line, from a killed run, is ignored)."""
    records = []
    for line in Path(path).read_text().splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return records


def plot_log(path: str | os.PathLike, records: list[dict]) -> None:
    """Plot the loss and the similarity terms over the iterations as PNG, atomically."""
    # deferred: only the plots need matplotlib, with the Agg backend chosen before anything draws
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    figure = Figure(figsize=(9, 3.5), dpi=100)
    loss_axes, sim_axes = figure.subplots(1, 2)
    steps = [r["iteration"] for r in records]
    loss_axes.plot(steps, [r["loss"] for r in records], color="black", linewidth=1)
    loss_axes.set(xlabel="iteration", ylabel="loss", title="loss")
    for key, colour in (("sim_full", "tab:blue"), ("sim_local", "tab:orange"), ("sim_displ", "tab:green")):
        values = [r.get(key) for r in records]
        if any(v is not None for v in values):
            sim_axes.plot(steps, [np.nan if v is None else v for v in values], color=colour, linewidth=1, label=key[4:])
    sim_axes.set(xlabel="iteration", ylabel="cosine similarity", title="similarity to the target")
    if sim_axes.lines:
        sim_axes.legend(loc="lower right")
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    with atomic_write(path) as stream:
        stream.write(buffer.getvalue())
