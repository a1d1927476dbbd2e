"""Shared test helpers: procedural meshes, devices, the one tiny CLIP of the test suite."""

from __future__ import annotations

import contextlib
import json
import signal
import subprocess
import tempfile
from pathlib import Path
from typing import Iterator

import open_clip
import pytest
import torch

from text2mesh.encoders import Encoder, load_encoder
from text2mesh.io import procedural

__all__ = ["procedural", "DEVICES", "cuda_only", "TINY_MODEL", "TINY_CONFIG", "register_tiny_model",
           "make_tiny_encoder", "ctrl_c_as_in_a_terminal", "interrupted", "reaped"]

cuda_only = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")

# Parametrize device-agnostic tests over this; the CUDA case is marked and skipped on CPU machines.
DEVICES = ["cpu", pytest.param("cuda", marks=[pytest.mark.cuda, cuda_only])]

TINY_MODEL = "t2m-test-tiny-vit"
TINY_CONFIG = {
    "embed_dim": 32,
    "vision_cfg": {"image_size": 64, "layers": 2, "width": 64, "patch_size": 16, "head_width": 32},
    "text_cfg": {"context_length": 16, "vocab_size": 49408, "width": 64, "heads": 2, "layers": 2},
}
"""A real open_clip CLIP architecture, small enough for unit tests: 64-pixel images, 32-d embeddings."""

_registered: list[str] = []


def register_tiny_model() -> str:
    """Register :data:`TINY_CONFIG` with open_clip under :data:`TINY_MODEL` (once per process)."""
    if not _registered:
        path = Path(tempfile.mkdtemp(prefix="t2m-open-clip-configs-")) / f"{TINY_MODEL}.json"
        path.write_text(json.dumps(TINY_CONFIG))
        open_clip.add_model_config(path)
        _registered.append(TINY_MODEL)
    return TINY_MODEL


def make_tiny_encoder(device: str = "cpu", seed: int = 0) -> Encoder:
    """The tiny CLIP loaded through :func:`load_encoder` with random weights drawn from ``seed``."""
    name = register_tiny_model()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return load_encoder(name, pretrained=None, device=device)


def ctrl_c_as_in_a_terminal() -> None:
    """``preexec_fn`` for a child that a test sends SIGINT: Ctrl-C's default action, as a terminal gives it.

    A child inherits an ignored SIGINT (a test run started in the background of a shell ignores it),
    and Python then leaves it ignored instead of raising KeyboardInterrupt.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def interrupted(process: subprocess.Popen, timeout_s: float = 30) -> tuple[str, str]:
    """Send the child Ctrl-C (SIGINT) and collect what it still prints: ``(stdout, stderr)``."""
    process.send_signal(signal.SIGINT)
    return process.communicate(timeout=timeout_s)


@contextlib.contextmanager
def reaped(process: subprocess.Popen) -> Iterator[subprocess.Popen]:
    """Hold a child for the ``with`` block and kill it on the way out if it still runs.

    A check that fails inside the block must not leave a viewer serving, or waiting, after the test.
    """
    try:
        yield process
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=30)
