"""``--follow``: which new live preview of a running run there is to show, for the window and the web viewer.

A run replaces its ``preview.ply`` and then its ``preview.json`` (each renamed into place,
:mod:`text2mesh.pipeline.run.watch`). A follower remembers which ``preview.json`` it last handed
out and, polled, says whether the run has written a newer one with its mesh beside it: what it
shows, the line the viewers print about it, and whether the run has ended with it. The viewers
only show it; how often to poll (:data:`POLL_S`) is theirs to keep, and both keep this one. Where
the files are is the run folder's to say (:class:`~text2mesh.pipeline.run.folders.RunFolder`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from text2mesh.pipeline.run.folders import RunFolder
from text2mesh.pipeline.run.watch import describe_preview

__all__ = ["POLL_S", "NewPreview", "PreviewFollower"]

POLL_S = 0.25
"""Seconds between two looks at the run's ``preview.json``: a run writes far less often than a view redraws."""

_ENDED = ("finished", "stopped")  # the preview states after which the run writes no new preview


@dataclasses.dataclass(frozen=True)
class NewPreview:
    """A preview the follower has not handed out before.

    Attributes:
        folder: the followed run folder.
        mesh_path: its ``preview.ply``, the mesh to show.
        state: its ``preview.json`` (iteration, iterations, similarity, state), as
            :meth:`~text2mesh.pipeline.run.folders.RunFolder.read_preview_state` reads it.
    """

    folder: Path
    mesh_path: Path
    state: dict

    @property
    def line(self) -> str:
        """What the viewers print about it: ``RUN: iteration 20 of 100, similarity 0.2500, running``."""
        return f"{self.folder}: {describe_preview(self.state)}"

    @property
    def ended(self) -> bool:
        """Whether the run has ended with this preview (finished, or stopped): no newer one will come."""
        return self.state.get("state") in _ENDED


class PreviewFollower:
    """The live preview of one run folder, handed out once per new ``preview.json``.

    Args:
        folder: the run folder followed (it may not hold a preview yet). The preview there when the
            follower is made counts as seen: the viewer has just loaded it.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self._run = RunFolder(folder)
        self._seen = _preview_stamp(self._run)

    def poll(self) -> NewPreview | None:
        """The run's preview if its ``preview.json`` changed since the last one handed out, else None.

        A preview is handed out once, whether or not the viewer manages to show it: a preview it
        refuses is not retried until the run writes the next one. A ``preview.json`` that cannot
        be read yet, or without its ``preview.ply``, is not taken, so the next poll looks again.
        """
        stamp = _preview_stamp(self._run)
        if stamp is None or stamp == self._seen:
            return None
        state = self._run.read_preview_state()
        mesh_path = self._run.preview.mesh
        if state is None or not mesh_path.is_file():
            return None
        self._seen = stamp
        return NewPreview(self.folder, mesh_path, state)


def _preview_stamp(run: RunFolder) -> tuple[int, int, int] | None:
    """What identifies the run's current ``preview.json`` (each write renames a new file into place, so
    its inode changes even within one tick of the clock); None when there is none."""
    try:
        stat = run.preview.state.stat()
    except OSError:
        return None
    return stat.st_mtime_ns, stat.st_ino, stat.st_size
