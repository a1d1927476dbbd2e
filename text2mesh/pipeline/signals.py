"""SIGINT and SIGTERM as a request to stop at the next safe point, shared by a run and a batch."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable

__all__ = ["StopRequest"]


class StopRequest:
    """Turns SIGINT/SIGTERM (or the caller's ``requested``) into a flag checked at safe points.

    A second signal raises KeyboardInterrupt: stop at once. Outside the main thread, where Python
    cannot install handlers, only ``requested`` counts.

    Args:
        requested: polled by :attr:`stopping` (e.g. a scheduler's cancellation); None: signals only.
    """

    def __init__(self, requested: Callable[[], bool] | None = None):
        self.signal: int | None = None
        self._requested = requested
        self._previous: dict = {}

    @property
    def stopping(self) -> bool:
        return self.signal is not None or (self._requested is not None and self._requested())

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        if self.signal is not None:
            raise KeyboardInterrupt
        self.signal = signum

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
