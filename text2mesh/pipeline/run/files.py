"""What a stylize run writes into its output directory, each file atomically.

    mesh.ply, mesh.obj, mesh.glb   the stylized mesh (vertex colours) in the input file's frame
    field.pt                       checkpoint: style weights (incl. the Fourier matrix B), settings,
                                   optimiser, scheduler, RNG state, iteration, log: resumable and
                                   re-appliable (:func:`~text2mesh.pipeline.apply.apply_style`)
    render.png, turntable.gif      renders from the anchor and around it
    log.jsonl                      one JSON object per iteration
    loss.png                       loss and similarity curves
    config.json                    every resolved setting, the anchor included

A file is written to a temporary name beside its destination and renamed into place, so a reader
(or a crash) never sees half a file.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from text2mesh.errors import ConfigError
from text2mesh.io.files import write_probe_error

__all__ = ["FILE_NAMES", "check_directory", "claim_directory", "earlier_outputs", "release_directory"]

FILE_NAMES = {
    "ply": "mesh.ply",
    "obj": "mesh.obj",
    "glb": "mesh.glb",
    "checkpoint": "field.pt",
    "render": "render.png",
    "turntable": "turntable.gif",
    "log": "log.jsonl",
    "plot": "loss.png",
    "config": "config.json",
}


def check_directory(directory: str | os.PathLike) -> None:
    """Fail early on an output directory that could not be created or written, creating nothing.

    The nearest existing folder on the path (the directory itself, or the ancestor its missing
    folders would be made in) gets a probe file, which is removed at once.

    Raises:
        ConfigError: the path or an ancestor is a file, or that folder is not writable.
    """
    path = Path(directory).expanduser().absolute()
    existing = path
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise ConfigError(f"--out {directory}: {existing} is a file, not a directory; choose another --out")
    error = write_probe_error(existing)
    if error is not None:
        reason = error.strerror or type(error).__name__
        raise ConfigError(f"--out {directory} is not writable ({reason}); choose another --out")


def claim_directory(directory: str | os.PathLike) -> list[Path]:
    """Create ``directory`` (and missing parents) and prove it writable with a probe file.

    Args:
        directory: the output directory.

    Returns:
        The directories this call created, deepest first (for :func:`release_directory`).

    Raises:
        ConfigError: the path is a file, cannot be created or is not writable. Nothing is left behind.
    """
    path = Path(directory).expanduser().absolute()
    if path.exists() and not path.is_dir():
        raise ConfigError(f"--out {directory} is a file, not a directory; choose another --out")
    missing = []
    parent = path
    while not parent.exists():
        missing.append(parent)
        parent = parent.parent
    created: list[Path] = []
    try:
        for folder in reversed(missing):
            folder.mkdir()
            created.insert(0, folder)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as error:
        release_directory(created)
        reason = error.strerror or type(error).__name__
        raise ConfigError(f"--out {directory} is not writable ({reason}); choose another --out") from None
    return created


def earlier_outputs(directory: str | os.PathLike) -> list[Path]:
    """The files of :data:`FILE_NAMES` that already exist in ``directory``."""
    path = Path(directory).expanduser()
    return [path / name for name in FILE_NAMES.values() if (path / name).is_file()]


def release_directory(created: list[Path]) -> None:
    """Remove the directories :func:`claim_directory` created, where they are still empty."""
    for folder in created:
        try:
            folder.rmdir()
        except OSError:
            break


