"""The transaction that claims a command's output folder: it appears whole or not at all.

Every file is written to a temporary name beside its destination and renamed into place, so a
reader (or a crash) never sees half a file; :class:`OutputFolder` makes a command's folder appear
whole: it refuses an occupied or unwritable folder before the work, and removes what a failed command
wrote. Which files a folder holds is :mod:`.folders`' to say.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from text2mesh.errors import ConfigError
from text2mesh.io.files import write_probe_error

__all__ = ["OutputFolder", "check_directory", "claim_directory", "existing_files", "release_directory"]


class OutputFolder:
    """A command's output directory, checked before the work and claimed only once it is done.

    ``check`` refuses an occupied or unwritable directory and creates nothing; ``writing`` creates
    it, removes the earlier output being replaced, and, when its body fails, removes every file the
    command owns there and the folders it made, so a failed command leaves nothing behind.

    Args:
        directory: the ``--out`` directory.
        earlier: the files of an earlier output of the same command in it (:func:`existing_files`).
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
    def writing(self, owned: Iterable[Path], replaced: Iterable[Path] = (),
                keep: Callable[[], bool] = lambda: False) -> Iterator[Path]:
        """Claim the directory, remove the earlier output and the files ``replaced`` lists, and run the body.

        Args:
            owned: every file the command may write there: removed when the body fails.
            replaced: more files to remove before writing (a stale part of the earlier output).
            keep: asked when the body fails; True keeps what it wrote (a resumable checkpoint).

        Yields:
            The directory.
        """
        created = claim_directory(self.path)
        for path in [*self.earlier, *replaced]:
            path.unlink(missing_ok=True)
        try:
            yield self.path
        except BaseException:
            if not keep():
                for path in owned:
                    path.unlink(missing_ok=True)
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


def existing_files(paths: Iterable[Path]) -> list[Path]:
    """The files of ``paths`` that exist: what an earlier output left (see :class:`OutputFolder`)."""
    return [path for path in paths if path.is_file()]


def release_directory(created: list[Path]) -> None:
    """Remove the directories :func:`claim_directory` created, where they are still empty."""
    for folder in created:
        try:
            folder.rmdir()
        except OSError:
            break


