"""Which torch device a setting names: the one parser of ``--device`` and ``device=`` arguments."""

from __future__ import annotations

import torch

from text2mesh.errors import ConfigError

__all__ = ["resolve_device"]


def resolve_device(name) -> torch.device:
    """``auto`` -> cuda when available, else cpu; anything else must name an available cpu or cuda device.

    Args:
        name: "auto", "cpu", "cuda", "cuda:N" or a ``torch.device``.

    Raises:
        ConfigError: not a device, a device type other than cpu/cuda, or CUDA asked for without CUDA.
    """
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise ConfigError(f"--device {name!r} is not a device; use auto, cpu, cuda or cuda:N") from None
    if device.type not in ("cpu", "cuda"):
        raise ConfigError(f"--device {name}: only cpu and cuda devices are supported; use auto, cpu, cuda or cuda:N")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"--device {name}: CUDA is not available here; use --device cpu")
    return device
