"""The arithmetic the encoder's towers run in: ``--precision auto|fp32|fp16|bf16``.

Only the CLIP image and text towers run in reduced precision, under ``torch.autocast``: their weights
stay fp32 in memory and autocast casts each matrix product and convolution, so the gradient that
reaches the renders is fp32 again. The field, the rasterizer and the loss never leave fp32.

``auto`` picks what the hardware does fast: fp16 on CUDA (the reference implementation's choice,
which runs CLIP in fp16 there), bf16 on CPUs with native bf16 instructions (AVX512-BF16 or AMX),
fp32 everywhere else (other CPUs emulate bf16 and get slower, and Apple's MPS is unmeasured).
:func:`speed_warning` says so before a run that asks for emulated arithmetic.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable

from text2mesh.errors import ConfigError

__all__ = ["PRECISIONS", "BF16_CPU_FLAGS", "check_precision", "resolve_precision", "native_bf16_cpu", "speed_warning",
           "autocast", "matmul_precision"]

PRECISIONS = ("auto", "fp32", "fp16", "bf16")
"""The choices of ``--precision`` (importable without torch: the command line's help lists them)."""


def check_precision(name) -> None:
    """Raise ConfigError unless ``name`` is one of :data:`PRECISIONS` (light: no torch)."""
    if name not in PRECISIONS:
        raise ConfigError(f"--precision must be one of {', '.join(PRECISIONS)}, got {name!r}")


BF16_CPU_FLAGS = frozenset({"avx512_bf16", "amx_bf16", "amx_tile"})
"""CPU feature flags (as Linux's /proc/cpuinfo names them) of instructions that compute in bf16."""
_NATIVE = {"bf16": (BF16_CPU_FLAGS, ("_is_avx512_bf16_supported", "_is_amx_tile_supported")),
           "fp16": (frozenset({"amx_fp16"}), ("_is_amx_fp16_supported",))}
"""Per reduced precision: the CPU flags that compute in it, and torch's checks of this CPU for them."""


def _native_cpu(precision: str, flags: Iterable[str] | None) -> bool:
    names, checks = _NATIVE[precision]
    if flags is not None:
        return not names.isdisjoint(flags)
    import torch  # deferred, as in every function here: PRECISIONS is read by the light command line

    return any(bool(getattr(torch.cpu, check, lambda: False)()) for check in checks)


def native_bf16_cpu(flags: Iterable[str] | None = None) -> bool:
    """Whether this CPU has bf16 instructions (AVX512-BF16 or AMX tiles) rather than emulating them.

    Args:
        flags: the CPU's feature flags as /proc/cpuinfo names them (``avx2``, ``avx512_bf16``, ...), to
            judge another CPU than this one (tests); None asks torch about this one.
    """
    return _native_cpu("bf16", flags)


def resolve_precision(name: str, device, flags: Iterable[str] | None = None) -> str:
    """The precision ``name`` means on ``device``: ``fp32``, ``fp16`` or ``bf16``.

    Args:
        name: one of :data:`PRECISIONS`.
        device: a ``torch.device`` (or its name) the encoder runs on.
        flags: the CPU's feature flags (:func:`native_bf16_cpu`); None: this CPU's.

    Raises:
        ConfigError: an unknown name.
    """
    import torch

    check_precision(name)
    kind = torch.device(device).type
    if name == "auto":
        if kind == "cuda":
            return "fp16"
        return "bf16" if kind == "cpu" and native_bf16_cpu(flags) else "fp32"
    return name


# Slowdown of an iteration against fp32 where the CPU emulates the arithmetic (autocast's backward is the
# bulk of it), measured on a 2-core AMD EPYC (Zen 3, AVX2, no bf16 instructions): the demo encoder in a
# 20-iteration stylize run of the example vase, 0.53 s an iteration in fp32, 3.7 s in bf16, 5.2 s in
# fp16 (7x, 10x; the issue that asked for this warning measured 6.4x in bf16); ViT-B-32 on 5 images
# (bench/iteration.py --draws 1 0 0) 1.61 s, 49.2 s, 54.5 s (31x, 34x).
_EMULATED_SLOWDOWN = {("demo", "bf16"): "7x", ("demo", "fp16"): "10x", ("clip", "bf16"): "30x",
                      ("clip", "fp16"): "35x"}


def speed_warning(name: str, device, encoder: str = "ViT-B-32", flags: Iterable[str] | None = None) -> str | None:
    """One line on a precision this CPU can only emulate (bf16 or fp16 without their instructions), else None.

    Args:
        name: the ``--precision`` asked for (auto and fp32 return None without importing torch).
        device: the device the encoder runs on, as ``--device`` names it (``auto`` included); only a CPU emulates.
        encoder: the encoder's name (``demo`` or an open_clip model): the slowdown differs.
        flags: the CPU's feature flags (:func:`native_bf16_cpu`); None: this CPU's.
    """
    if name not in ("bf16", "fp16"):
        return None
    import torch

    from text2mesh.devices import resolve_device

    device = resolve_device(device) if device == "auto" else torch.device(device)  # the run checks the device
    if device.type != "cpu":
        return None
    if _native_cpu(name, flags):  # fp16 on AMX-FP16 is unmeasured, but not emulated
        return None
    why = f"this CPU has no {name} instructions ({'AVX512-BF16 or AMX' if name == 'bf16' else 'AMX-FP16'})"
    slowdown = _EMULATED_SLOWDOWN["demo" if encoder == "demo" else "clip", name]
    auto = resolve_precision("auto", device, flags)
    return (f"--precision {name} on the CPU: {why}, so torch emulates it and each iteration runs about {slowdown} "
            f"slower than in fp32; --precision auto picks {auto} here (drop the flag)")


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
