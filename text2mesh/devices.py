"""Which torch device a setting names: the one parser of ``--device`` and ``device=`` arguments."""

from __future__ import annotations

import torch

from text2mesh.errors import ConfigError

__all__ = ["resolve_device"]


def resolve_device(name) -> torch.device:
    """``auto`` -> cuda when available, else cpu; anything else must name an available cpu, cuda or mps device.

    Apple's MPS is taken only when named: the same code path runs there, but no test covers it.

    Args:
        name: "auto", "cpu", "cuda", "cuda:N", "mps" or a ``torch.device``.

    Raises:
        ConfigError: not a device, a device type other than cpu/cuda/mps, or one that is not available.
    """
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise ConfigError(f"--device {name!r} is not a device; use auto, cpu, cuda, cuda:N or mps") from None
    if device.type not in ("cpu", "cuda", "mps"):
        raise ConfigError(f"--device {name}: only cpu, cuda and mps devices are supported; use auto, cpu, cuda, "
                          f"cuda:N or mps")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"--device {name}: CUDA is not available here; use --device cpu")
    if device.type == "mps" and not torch.backends.mps.is_available():
        raise ConfigError(f"--device {name}: Apple's MPS is not available here (it needs an Apple GPU and a torch "
                          f"built for it); use --device cpu")
    return device
