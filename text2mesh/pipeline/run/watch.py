"""The live preview of a run: ``preview.ply`` and ``preview.json``, replaced as it trains.

Every ``--preview-every`` iterations the loop writes the current stylized mesh (in the input file's
frame, with its colours) to ``preview.ply`` and then what it shows to ``preview.json``: the
iteration, the run's length, the similarity and the state (running, finishing, stopped,
finished). Both are written to a temporary name and renamed into place, so a reader (``view
--follow``, or a program on another machine's shared disk) never sees half a file. When the
training ends the preview is a copy of ``mesh.ply``.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
from pathlib import Path

import numpy as np

from text2mesh.io import save_mesh
from text2mesh.io.files import atomic_write
from text2mesh.pipeline.run.logs import read_json_object, write_json

__all__ = ["PREVIEW_STATES", "PreviewFiles", "preview_interval", "write_preview", "copy_preview", "set_preview_state",
           "read_preview_state", "describe_preview",
           "mark_preview_stopped"]

PREVIEW_STATES = ("running", "finishing", "stopped", "finished")
"""running: training; finishing: trained, the outputs being made; stopped: a signal stopped it
(``--resume`` continues); finished: every output is made."""

_DEFAULT_UPDATES = 50  # about every 2% of the run


@dataclasses.dataclass(frozen=True)
class PreviewFiles:
    """The two files of a live preview (a run folder's ``preview``).

    Attributes:
        mesh: preview.ply, the stylized mesh as it is now.
        state: preview.json, what the mesh shows (:data:`PREVIEW_STATES`).
    """

    mesh: Path
    state: Path


def preview_interval(preview_every: int | None, iterations: int) -> int:
    """Iterations between previews: ``preview_every``, or about 2% of ``iterations`` when None; 0: none."""
    if preview_every is not None:
        return preview_every
    return max(1, round(iterations / _DEFAULT_UPDATES))


def write_preview(files: PreviewFiles, mesh, vertices: np.ndarray, colors: np.ndarray, *, iteration: int,
                  iterations: int, similarity: float | None) -> None:
    """Replace the preview with the stylized mesh after ``iteration`` (as :func:`~text2mesh.pipeline.outputs.meshes.save_meshes` takes it).

    Args:
        files: the run folder's preview.
        mesh: the loaded mesh (its normalization maps back to the file's frame).
        vertices: [V, 3] float, the displaced normalized vertices; colors: [V, 3] float in [0, 1].
        iteration, iterations: the iterations done and the run's length.
        similarity: the last iteration's mean similarity.
    """
    stylized = dataclasses.replace(mesh, vertices=np.asarray(vertices, dtype=np.float32))
    save_mesh(stylized, files.mesh, colors=np.asarray(colors, dtype=np.float32))
    set_preview_state(files, "running", iteration=iteration, iterations=iterations, similarity=similarity)


def copy_preview(files: PreviewFiles, mesh_ply: str | os.PathLike, state: str, *, iteration: int, iterations: int,
                 similarity: float | None) -> None:
    """Make the preview a copy of the run's ``mesh_ply`` (just written) in ``state``."""
    with open(mesh_ply, "rb") as source, atomic_write(files.mesh) as copy:
        shutil.copyfileobj(source, copy)
    set_preview_state(files, state, iteration=iteration, iterations=iterations, similarity=similarity)


def set_preview_state(files: PreviewFiles, state: str, *, iteration: int, iterations: int,
                      similarity: float | None) -> None:
    """Write ``preview.json``: what the preview shows, atomically."""
    if state not in PREVIEW_STATES:
        raise ValueError(f"unknown preview state {state!r}")
    write_json(files.state,
               {"iteration": iteration, "iterations": iterations, "similarity": similarity, "state": state})


def mark_preview_stopped(files: PreviewFiles) -> None:
    """Say ``stopped`` in a preview that still says running or finishing (the run failed or was stopped)."""
    state = read_preview_state(files)
    if state is not None and state["state"] in ("running", "finishing"):
        set_preview_state(files, "stopped", iteration=state.get("iteration"), iterations=state.get("iterations"),
                          similarity=state.get("similarity"))


def read_preview_state(files: PreviewFiles) -> dict | None:
    """``preview.json``; None when there is none (yet) or it is unreadable."""
    state = read_json_object(files.state)
    return state if state is not None and state.get("state") in PREVIEW_STATES else None


def describe_preview(state: dict) -> str:
    """One line of what a preview shows: ``iteration 120 of 1500, similarity 0.2412, running``."""
    similarity = state.get("similarity")
    shown = "" if not isinstance(similarity, (int, float)) else f", similarity {similarity:.4f}"
    return f"iteration {state.get('iteration')} of {state.get('iterations')}{shown}, {state.get('state')}"
