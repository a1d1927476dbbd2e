"""Differentiable image augmentations of the stylize loop (the paper's global and local views).

* global: a random perspective warp of the whole render (distortion 0.5, always applied);
* local: a random crop of 10% of the image area, resized back to full size, then the same
  random perspective warp.

The warps are torchvision's ``transforms.v2.functional`` kernels; their parameters are drawn here
from a ``torch.Generator`` with the distributions of ``v2.RandomPerspective`` and
``v2.RandomResizedCrop`` (which only read the global RNG), so a seeded generator gives the same
augmentations on every device. Every image of a batch gets its own parameters. Areas a warp
uncovers are filled with white, the renderer's background.
"""

from __future__ import annotations

import math

import torch
from torchvision.transforms.v2 import functional as TF

from text2mesh.errors import ConfigError

__all__ = ["global_augment", "local_augment", "DISTORTION", "CROP_AREA"]

DISTORTION = 0.5
"""Perspective distortion scale: each corner moves by up to this fraction of half the image side."""

CROP_AREA = 0.1
"""Fraction of the image area kept by the local crop."""

_CROP_RATIO = (3 / 4, 4 / 3)
_FILL = 1.0


def _check(images: torch.Tensor, generator: torch.Generator) -> None:
    if not isinstance(images, torch.Tensor) or images.ndim != 4 or images.shape[1] != 3:
        shape = tuple(images.shape) if isinstance(images, torch.Tensor) else type(images).__name__
        raise ConfigError(f"augmentations take images [B, 3, H, W], got {shape}")
    if not images.is_floating_point():
        raise ConfigError(f"augmentations take float images in [0, 1], got dtype {images.dtype}")
    if not isinstance(generator, torch.Generator):
        raise ConfigError(f"augmentations need a torch.Generator, got {type(generator).__name__}")


def _randint(low: int, high: int, generator: torch.Generator) -> int:
    """Uniform integer in [low, high)."""
    return int(torch.randint(low, high, (1,), generator=generator, device=generator.device))


def _uniform(low: float, high: float, generator: torch.Generator) -> float:
    return low + (high - low) * float(torch.rand((), generator=generator, device=generator.device))


def _perspective(image: torch.Tensor, generator: torch.Generator, distortion: float) -> torch.Tensor:
    """Warp one image ``[3, H, W]``; corners move inward by up to ``distortion`` x half a side."""
    height, width = image.shape[-2:]
    dx = int(distortion * (width // 2))
    dy = int(distortion * (height // 2))
    start = [[0, 0], [width - 1, 0], [width - 1, height - 1], [0, height - 1]]
    end = [
        [_randint(0, dx + 1, generator), _randint(0, dy + 1, generator)],
        [_randint(width - dx - 1, width, generator), _randint(0, dy + 1, generator)],
        [_randint(width - dx - 1, width, generator), _randint(height - dy - 1, height, generator)],
        [_randint(0, dx + 1, generator), _randint(height - dy - 1, height, generator)],
    ]
    # torchvision's fill path blends in place (not differentiable); zero padding of the image
    # shifted by the fill value is the same blend: mask * (img - fill) + fill.
    return TF.perspective(image - _FILL, start, end, fill=None) + _FILL


def _crop_box(height: int, width: int, generator: torch.Generator) -> tuple[int, int, int, int]:
    """(top, left, h, w) of a crop of ``CROP_AREA`` of the image, aspect ratio in [3/4, 4/3]."""
    area = CROP_AREA * height * width
    log_low, log_high = math.log(_CROP_RATIO[0]), math.log(_CROP_RATIO[1])
    for _ in range(10):
        ratio = math.exp(_uniform(log_low, log_high, generator))
        w = round(math.sqrt(area * ratio))
        h = round(math.sqrt(area / ratio))
        if 0 < w <= width and 0 < h <= height:
            return _randint(0, height - h + 1, generator), _randint(0, width - w + 1, generator), h, w
    side = max(1, round(math.sqrt(area)))
    h, w = min(side, height), min(side, width)
    return (height - h) // 2, (width - w) // 2, h, w


def global_augment(images: torch.Tensor, generator: torch.Generator, distortion: float = DISTORTION) -> torch.Tensor:
    """Random perspective warp of each whole image.

    Args:
        images: [B, 3, H, W] float, values in [0, 1], white background; may require grad.
        generator: the source of the random parameters (any device).
        distortion: corner displacement as a fraction of half the image side (0 = identity).

    Returns:
        [B, 3, H, W], same dtype and device, differentiable w.r.t. ``images``.
    """
    _check(images, generator)
    return torch.stack([_perspective(image, generator, distortion) for image in images])


def local_augment(
    images: torch.Tensor, generator: torch.Generator, distortion: float = DISTORTION, crop: bool = True
) -> torch.Tensor:
    """Random crop of 10% of the area, resized back to [H, W], then a random perspective warp.

    Args:
        images: [B, 3, H, W] float, values in [0, 1], white background; may require grad.
        generator: the source of the random parameters (any device).
        distortion: corner displacement as a fraction of half the image side (0 = no warp).
        crop: False skips the crop (the paper's "no crop" ablation): then this is a global warp.

    Returns:
        [B, 3, H, W], same dtype and device, differentiable w.r.t. ``images``.
    """
    _check(images, generator)
    height, width = images.shape[-2:]
    out = []
    for image in images:
        if crop:
            top, left, h, w = _crop_box(height, width, generator)
            # a crop is only ever enlarged, where antialiasing changes nothing but the cost
            image = TF.resized_crop(image, top, left, h, w, [height, width], antialias=False)
        out.append(_perspective(image, generator, distortion))
    return torch.stack(out)
