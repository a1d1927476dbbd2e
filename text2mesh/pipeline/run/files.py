"""The folders the commands write: every file name, and the transaction that claims a folder.

A stylize run folder (:data:`FILE_NAMES`, :data:`TEXTURE_FILES`)::

    mesh.ply, mesh.obj, mesh.glb   the stylized mesh (vertex colours) in the input file's frame
    field.pt                       checkpoint: style weights (incl. the Fourier matrix B), settings,
                                   optimiser, scheduler, RNG state, iteration, log: resumable and
                                   re-appliable (:func:`~text2mesh.pipeline.apply.apply_style`)
    render.png, turntable.gif      renders from the anchor and around it
    log.jsonl                      one JSON object per iteration
    loss.png                       loss and similarity curves
    config.json                    every resolved setting, the anchor included (:mod:`.record`)
    preview.ply, preview.json      the live preview while it runs (:mod:`.watch`); at the end mesh.ply
    mesh_textured.*, *.png maps    the textured copy (``--texture``, ``bake``)
    metrics.json                   ``evaluate``'s scores of the run

``apply`` writes the mesh files, render.png and :data:`APPLY_RECORD`; ``morph`` its frames and
:data:`MORPH_FILES`; a batch folder holds one run folder per job (each with :data:`JOB_FILE`), its
:data:`SUMMARY_FILE` and :data:`JOB_LOG`; ``evaluate --out`` and batches write :data:`METRICS_TABLE`
and :data:`REPORT_PAGE`.

Every file is written to a temporary name beside its destination and renamed into place, so a
reader (or a crash) never sees half a file; :class:`OutputFolder` makes a command's folder appear
whole or not at all.
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from text2mesh.errors import ConfigError
from text2mesh.io.files import write_probe_error

__all__ = ["FILE_NAMES", "TEXTURE_FILES", "APPLY_RECORD", "APPLY_FILES", "METRICS_FILE", "METRICS_TABLE", "REPORT_PAGE",
           "RUN_FOLDER_FILES",
           "SUMMARY_FILE", "JOB_FILE", "JOB_LOG", "MORPH_FILES", "morph_frame_name", "is_morph_file",
           "OutputFolder", "check_directory", "claim_directory", "earlier_outputs", "release_directory"]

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
    "preview": "preview.ply",
    "preview_state": "preview.json",
}
"""A stylize run's own files, by kind."""

TEXTURE_FILES = {
    "glb": "mesh_textured.glb", "obj": "mesh_textured.obj", "mtl": "mesh_textured.mtl",
    "color": "texture.png", "normal": "normal.png", "displacement": "displacement.png",
    "render": "render_textured.png",
}
"""The textured copy's files, by kind: they are made, and removed, together."""

APPLY_RECORD = "apply.json"
METRICS_FILE = "metrics.json"
METRICS_TABLE = "metrics.csv"
REPORT_PAGE = "report.html"
SUMMARY_FILE = "summary.csv"
JOB_FILE = "job.json"
JOB_LOG = "batch.log"
MORPH_FILES = {"record": "morph.json", "gif": "morph.gif", "sheet": "morph_sheet.png"}
RUN_FOLDER_FILES = (*FILE_NAMES.values(), *TEXTURE_FILES.values(), METRICS_FILE)
"""Every file of a stylize run folder but a batch's :data:`JOB_FILE`: the run's own, and ``evaluate``'s scores of it."""
APPLY_FILES = (FILE_NAMES["ply"], FILE_NAMES["obj"], FILE_NAMES["glb"], FILE_NAMES["render"], APPLY_RECORD,
               *TEXTURE_FILES.values())
"""Every file ``apply`` may write."""

_MORPH_FILE = re.compile(r"morph(_\d{3,}\.(ply|glb)|\.gif|_sheet\.png|\.json)")


def morph_frame_name(index: int, suffix: str = ".ply") -> str:
    """The file name of a morph's frame ``index`` (morph_000.ply, ...)."""
    return f"morph_{index:03d}{suffix}"


def is_morph_file(name: str) -> bool:
    """Whether ``name`` is one of the files a morph writes."""
    return _MORPH_FILE.fullmatch(name) is not None


class OutputFolder:
    """A command's output directory, checked before the work and claimed only once it is done.

    ``check`` refuses an occupied or unwritable directory and creates nothing; ``writing`` creates
    it, removes the earlier output being replaced, and, when its body fails, removes every file the
    command owns there and the folders it made, so a failed command leaves nothing behind.

    Args:
        directory: the ``--out`` directory.
        earlier: the files of an earlier output of the same command in it.
        holds: what those files are, for the refusal ("a morph").
        advice: what to do instead, for the refusal.
    """

    def __init__(self, directory: str | os.PathLike, earlier: list[Path], *, holds: str,
                 advice: str = "choose another --out or replace it with --overwrite"):
        self.path = Path(directory)
        self.earlier = earlier
        self._holds, self._advice = holds, advice

    def check(self, overwrite: bool) -> None:
        """Refuse an earlier output (unless ``overwrite``) and an unwritable directory, creating nothing.

        Raises:
            ConfigError: naming the earlier output or why the directory cannot be written.
        """
        if self.earlier and not overwrite:
            raise ConfigError(f"--out {self.path} already holds {self._holds} ({self.earlier[0].name}, ...); "
                              f"{self._advice}")
        check_directory(self.path)

    @contextmanager
    def writing(self, owned: Iterable[str], replaced: Iterable[str] = (),
                keep: Callable[[], bool] = lambda: False) -> Iterator[Path]:
        """Claim the directory, remove the earlier output and what ``replaced`` names, and run the body.

        Args:
            owned: names of every file the command may write there: removed when the body fails.
            replaced: more names to remove before writing (a stale part of the earlier output).
            keep: asked when the body fails; True keeps what it wrote (a resumable checkpoint).

        Yields:
            The directory.
        """
        created = claim_directory(self.path)
        for path in [*self.earlier, *(self.path / name for name in replaced)]:
            path.unlink(missing_ok=True)
        try:
            yield self.path
        except BaseException:
            if not keep():
                for name in owned:
                    (self.path / name).unlink(missing_ok=True)
                release_directory(created)
            raise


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


def earlier_outputs(directory: str | os.PathLike, names: Iterable[str] | None = None) -> list[Path]:
    """The files of ``names`` that already exist in ``directory``; default: :data:`RUN_FOLDER_FILES`, so that
    replacing a run (``--overwrite``) leaves none of its files beside the new one."""
    path = Path(directory).expanduser()
    return [path / name for name in (RUN_FOLDER_FILES if names is None else names) if (path / name).is_file()]


def release_directory(created: list[Path]) -> None:
    """Remove the directories :func:`claim_directory` created, where they are still empty."""
    for folder in created:
        try:
            folder.rmdir()
        except OSError:
            break


