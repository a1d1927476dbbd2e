"""Progress of a long step: a bar on a terminal, a plain line every 5% in logs and pipes (on stderr)."""

from __future__ import annotations

import sys
import time
from contextlib import contextmanager

from tqdm import tqdm

__all__ = ["progress_bar"]


class _PlainProgress:
    """Progress as a plain line every ``every`` steps, for logs and pipes (no carriage returns)."""

    def __init__(self, description: str, total: int, start: int, every: int, units: str):
        self.description, self.total, self.done, self.every, self.units = description, total, start, every, units
        self.began, self.first = time.perf_counter(), start
        self.values: dict[str, str] = {}

    def set_postfix(self, **values: str) -> None:
        self.values = values

    def update(self, count: int) -> None:
        self.done += count
        if self.done % self.every and self.done != self.total:
            return
        rate = (time.perf_counter() - self.began) / max(self.done - self.first, 1)
        left = rate * (self.total - self.done) / 60
        shown = "".join(f", {name} {value}" for name, value in self.values.items())
        print(f"{self.description}: {self.done}/{self.total} {self.units}{shown}, {left:.1f} min left",
              file=sys.stderr, flush=True)

    def close(self) -> None:
        pass


@contextmanager
def progress_bar(total: int, *, description: str, units: str, start: int = 0, enabled: bool = True):
    """A progress display of ``total`` steps, ``start`` of them done; ``update(n)`` and ``set_postfix(**values)``.

    Args:
        total: the steps of the whole task.
        description: its name, the first word of every line.
        units: what a step is, plural ("iterations", "chunks").
        start: steps done before (a resumed run).
        enabled: False shows nothing.
    """
    if enabled and not sys.stderr.isatty():
        bar = _PlainProgress(description, total, start, max(1, total // 20), units)
    else:
        bar = tqdm(total=total, initial=start, desc=description, unit=units, disable=not enabled, dynamic_ncols=True)
    try:
        yield bar
    finally:
        bar.close()
