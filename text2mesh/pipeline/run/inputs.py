"""The files a run read besides its mesh, recorded so that a later reading is the same one.

A ``--region @FILE`` and an ``--image FILE`` are read again by ``--resume`` (the regions and the
image target) and by ``evaluate`` (the regions). The run records each one's absolute path and the
SHA-256 of its bytes (``resolved.inputs`` of ``config.json``); a reader from any directory finds the
file, and one that was edited or removed since is refused in one line instead of silently changing
the masks or the target.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from text2mesh.errors import ConfigError
from text2mesh.pipeline.settings.stylize import StylizeConfig

__all__ = ["input_files", "input_digests", "check_inputs", "absolute_inputs"]

_CHUNK = 1 << 20


def input_files(config: StylizeConfig, *, regions_only: bool = False) -> list[tuple[str, str]]:
    """``(flag, path)`` of each file ``config`` reads besides its meshes: the region index files, then the image.

    Args:
        config: settings whose paths are absolute (as a resolved run records them).
        regions_only: leave out the image (``evaluate`` reads only the regions).
    """
    files = [(f"--region {name}", name[1:]) for name, _ in config.regions if name.startswith("@")]
    if config.image is not None and not regions_only:
        files.append(("--image", config.image))
    return files


def _digest(path: str) -> str | None:
    """SHA-256 of the file's bytes, or None when it cannot be read."""
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as file:
            while chunk := file.read(_CHUNK):
                digest.update(chunk)
    except OSError:
        return None
    return digest.hexdigest()


def input_digests(config: StylizeConfig) -> dict[str, str] | None:
    """``{absolute path: sha256}`` of every file of :func:`input_files` (None: the run reads none)."""
    digests = {path: _digest(path) for _, path in input_files(config)}
    return {path: digest for path, digest in digests.items() if digest is not None} or None


def check_inputs(config: StylizeConfig, recorded: dict[str, str] | None, where, *, regions_only: bool = False,
                 fix: str = "restore it, or start a new run") -> None:
    """Refuse a recorded input file that is gone or differs from what the run read.

    Args:
        config: the run's recorded settings.
        recorded: the run's ``resolved.inputs`` (None: a record that predates them; nothing is checked).
        where: the run, for the message.
        regions_only: check only the region files.
        fix: what the message says to do.

    Raises:
        ConfigError: a file that cannot be read, or whose bytes changed since the run read them.
    """
    if not recorded:
        return
    for flag, path in input_files(config, regions_only=regions_only):
        if path not in recorded:
            continue
        now = _digest(path)
        if now is None:
            raise ConfigError(f"{where}: {flag} ({path}) cannot be read any more; {fix}")
        if now != recorded[path]:
            raise ConfigError(f"{where}: {flag} ({path}) changed since the run read it (its bytes differ); {fix}")


def absolute_inputs(config: StylizeConfig) -> dict:
    """The ``image`` and ``regions`` of ``config`` with absolute file paths (for ``dataclasses.replace``)."""
    def absolute(path: str) -> str:
        return str(Path(path).expanduser().absolute())

    regions = tuple(("@" + absolute(name[1:]) if name.startswith("@") else name, prompt)
                    for name, prompt in config.regions)
    return {"image": None if config.image is None else absolute(config.image), "regions": regions}
