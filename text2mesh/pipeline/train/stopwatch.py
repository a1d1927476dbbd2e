"""Wall time per named section of an iteration, for the profile ``bench/iteration.py`` prints."""

from __future__ import annotations

import time
from contextlib import contextmanager

import torch

__all__ = ["Stopwatch", "untimed"]


class Stopwatch:
    """Accumulates wall time per named section (synchronising CUDA so the times are real)."""

    def __init__(self, device: torch.device):
        self.device = device
        self.seconds: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str):
        self._sync()
        start = time.perf_counter()
        yield
        self._sync()
        self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start

    def _sync(self) -> None:
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)


@contextmanager
def untimed(name: str):
    yield
