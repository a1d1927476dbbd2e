"""The arithmetic the encoder's towers run in: ``--precision auto|fp32|fp16|bf16``.

Only the CLIP image and text towers run in reduced precision, under ``torch.autocast``: their weights
stay fp32 in memory and autocast casts each matrix product and convolution, so the gradient that
reaches the renders is fp32 again. The field, the rasterizer and the loss never leave fp32.

``auto`` picks what the hardware does fast: fp16 on CUDA (the reference implementation's choice,
which runs CLIP in fp16 there), bf16 on CPUs with native bf16 instructions (AVX512-BF16 or AMX),
fp32 everywhere else (other CPUs emulate bf16 and get slower, and Apple's MPS is unmeasured).
"""

from __future__ import annotations

import contextlib

from text2mesh.errors import ConfigError

__all__ = ["PRECISIONS", "check_precision", "resolve_precision", "native_bf16_cpu", "autocast", "matmul_precision"]

PRECISIONS = ("auto", "fp32", "fp16", "bf16")
"""The choices of ``--precision`` (importable without torch: the command line's help lists them)."""


def check_precision(name) -> None:
    """Raise ConfigError unless ``name`` is one of :data:`PRECISIONS` (light: no torch)."""
    if name not in PRECISIONS:
        raise ConfigError(f"--precision must be one of {', '.join(PRECISIONS)}, got {name!r}")


def native_bf16_cpu() -> bool:
    """Whether this CPU has bf16 instructions (AVX512-BF16 or AMX tiles) rather than emulating them."""
    import torch  # deferred, as in every function here: PRECISIONS is read by the light command line

    checks = (getattr(torch.cpu, "_is_avx512_bf16_supported", None), getattr(torch.cpu, "_is_amx_tile_supported", None))
    return any(check is not None and bool(check()) for check in checks)


def resolve_precision(name: str, device) -> str:
    """The precision ``name`` means on ``device``: ``fp32``, ``fp16`` or ``bf16``.

    Args:
        name: one of :data:`PRECISIONS`.
        device: a ``torch.device`` (or its name) the encoder runs on.

    Raises:
        ConfigError: an unknown name.
    """
    import torch

    check_precision(name)
    kind = torch.device(device).type
    if name == "auto":
        if kind == "cuda":
            return "fp16"
        return "bf16" if kind == "cpu" and native_bf16_cpu() else "fp32"
    return name


def autocast(precision: str, device):
    """A context in which the encoder's operations run at ``precision`` (a no-op for fp32)."""
    import torch

    if precision == "fp32":
        return contextlib.nullcontext()
    dtype = {"fp16": torch.float16, "bf16": torch.bfloat16}[precision]
    return torch.autocast(device_type=torch.device(device).type, dtype=dtype)


@contextlib.contextmanager
def matmul_precision(precision: str, device):
    """TF32 for the fp32 matrix products on CUDA while the run is not strict fp32, restored afterwards."""
    import torch

    if torch.device(device).type != "cuda" or precision == "fp32":
        yield
        return
    previous = torch.get_float32_matmul_precision()
    previous_cudnn = torch.backends.cudnn.allow_tf32
    torch.set_float32_matmul_precision("high")
    torch.backends.cudnn.allow_tf32 = True
    try:
        yield
    finally:
        torch.set_float32_matmul_precision(previous)
        torch.backends.cudnn.allow_tf32 = previous_cudnn
