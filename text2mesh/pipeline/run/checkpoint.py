"""The checkpoint format (``field.pt``): a run's resumable state, and its style field loaded back."""

from __future__ import annotations

import dataclasses
import io
import os
from dataclasses import dataclass
from pathlib import Path

import torch

from text2mesh.errors import ConfigError
from text2mesh.io.files import atomic_write

__all__ = ["Checkpoint", "save_checkpoint", "load_checkpoint", "CHECKPOINT_FORMAT", "CHECKPOINT_VERSION"]


CHECKPOINT_FORMAT = "text2mesh-style-field"


CHECKPOINT_VERSION = 1


@dataclass
class Checkpoint:
    """The resumable state of a run (``field.pt``).

    Attributes:
        config: the resolved settings (``dataclasses.asdict`` of a StylizeConfig).
        anchor: (azimuth, elevation) in degrees.
        iteration: optimisation steps done.
        model: state dict of the style model (the Fourier matrix B is the buffer ``encoding.B``).
        optimizer, scheduler: their state dicts.
        generator: state of the view/augmentation generator (uint8 tensor).
        log: the per-iteration records so far.
        n_vertices: vertex count of the mesh the style was trained on.
        encoder: identity (weights hash) of the encoder the run used.
    """

    config: dict
    anchor: tuple[float, float]
    iteration: int
    model: dict
    optimizer: dict
    scheduler: dict
    generator: torch.Tensor
    log: list[dict]
    n_vertices: int
    encoder: str


def save_checkpoint(path: str | os.PathLike, checkpoint: Checkpoint) -> None:
    """Write ``checkpoint`` atomically with torch.save (tensors moved to the CPU)."""
    payload = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, **dataclasses.asdict(checkpoint)}
    buffer = io.BytesIO()
    torch.save(_to_cpu(payload), buffer)
    with atomic_write(path) as stream:
        stream.write(buffer.getvalue())


def _to_cpu(value):
    if isinstance(value, torch.Tensor):
        return value.detach().cpu()
    if isinstance(value, dict):
        return {k: _to_cpu(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_to_cpu(v) for v in value)
    return value


def load_checkpoint(path: str | os.PathLike,
                    missing: str = "--resume takes the --out directory of an earlier run") -> Checkpoint:
    """Read a ``field.pt`` written by :func:`save_checkpoint`.

    Args:
        path: the file (a run folder's field.pt).
        missing: what the message says to do when there is none.

    Raises:
        ConfigError: missing, unreadable or not a text2mesh checkpoint.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such checkpoint; {missing}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many kinds for a damaged or foreign file
        raise ConfigError(f"{path}: not a readable checkpoint ({str(error).splitlines()[0][:120]})") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ConfigError(f"{path} is not a text2mesh style checkpoint")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise ConfigError(f"{path} has checkpoint version {payload.get('version')}; this text2mesh reads {CHECKPOINT_VERSION}")
    fields = {f.name for f in dataclasses.fields(Checkpoint)}
    try:
        checkpoint = Checkpoint(**{k: v for k, v in payload.items() if k in fields})
    except TypeError as error:
        raise ConfigError(f"{path} is an incomplete checkpoint ({error})") from None
    checkpoint.anchor = tuple(float(a) for a in checkpoint.anchor)
    return checkpoint
