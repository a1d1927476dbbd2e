"""The jobs running in one app, by user: what the cancel button, the cleanup and the shutdown act on."""

from __future__ import annotations

import threading
from pathlib import Path

from text2mesh.pipeline.app.jobs import Job

__all__ = ["Running"]


class Running:
    """A thread-safe registry of running jobs (each handler of the app runs in a thread of its own)."""

    def __init__(self):
        self._jobs: dict[str, list[Job]] = {}
        self._lock = threading.Lock()

    def add(self, owner: str, job: Job) -> None:
        with self._lock:
            self._jobs.setdefault(owner, []).append(job)

    def remove(self, owner: str, job: Job) -> None:
        with self._lock:
            jobs = self._jobs.get(owner, [])
            if job in jobs:
                jobs.remove(job)

    def cancel(self, owner: str) -> int:
        """Cancel every running job of ``owner`` (each saves its checkpoint); returns how many."""
        with self._lock:
            jobs = list(self._jobs.get(owner, []))
        for job in jobs:
            job.cancel()
        return len(jobs)

    def cancel_all(self) -> int:
        """Cancel every job (the server is stopping)."""
        with self._lock:
            owners = list(self._jobs)
        return sum(self.cancel(owner) for owner in owners)

    def wait(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for every job to end (each cancelled one saves its checkpoint first)."""
        import time

        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if not any(job.active for jobs in self._jobs.values() for job in jobs):
                    return True
            time.sleep(0.2)
        return False

    def folders(self) -> set[Path]:
        """The folders of the running jobs, which the cleanup leaves alone however old."""
        with self._lock:
            return {job.folder.path.resolve() for jobs in self._jobs.values() for job in jobs}
