"""Differentiable image augmentations of the stylize loop (the paper's global and local views).

* global: a random perspective warp of the whole render (distortion 0.5, always applied);
* local: a random crop of 10% of the image area, resized back to full size, then the same
  random perspective warp.

The parameters follow the distributions of torchvision's ``v2.RandomPerspective`` (each corner
moves inward by up to ``distortion`` x half a side) and ``v2.RandomResizedCrop`` (area fraction
0.1, aspect ratio log-uniform in [3/4, 4/3]); they are drawn here from a ``torch.Generator``, a
different set per image, so a seeded generator gives the same augmentations on every device.
The warps are applied to the whole batch at once (one ``grid_sample`` per warp), with the
sampling conventions of torchvision's ``perspective`` and of bilinear ``resize`` (the tests use
those kernels as the oracle). Areas a warp uncovers are filled with white, the renderer's
background.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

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


def _uniform(shape, generator: torch.Generator) -> torch.Tensor:
    return torch.rand(shape, generator=generator, device=generator.device, dtype=torch.float64).cpu()


def perspective_endpoints(count: int, height: int, width: int, distortion: float,
                          generator: torch.Generator) -> torch.Tensor:
    """Where the corners (top-left, top-right, bottom-right, bottom-left) of each image go.

    Returns:
        [count, 4, 2] float64 integer-valued (x, y) pixel positions.
    """
    dx, dy = int(distortion * (width // 2)), int(distortion * (height // 2))
    # integers uniform in [0, d] inward from each corner, as RandomPerspective draws them
    inward = torch.floor(_uniform((count, 4, 2), generator) * torch.tensor([dx + 1, dy + 1], dtype=torch.float64))
    corner = torch.tensor([[0, 0], [width - 1, 0], [width - 1, height - 1], [0, height - 1]], dtype=torch.float64)
    direction = torch.tensor([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=torch.float64)
    return corner + direction * inward


def crop_boxes(count: int, height: int, width: int, generator: torch.Generator) -> torch.Tensor:
    """Crops of ``CROP_AREA`` of the image with aspect ratio in [3/4, 4/3].

    Returns:
        [count, 4] int64 rows (top, left, crop height, crop width).
    """
    area = CROP_AREA * height * width
    draws = _uniform((count, 3), generator)
    ratio = torch.exp(math.log(_CROP_RATIO[0]) + draws[:, 0] * math.log(_CROP_RATIO[1] / _CROP_RATIO[0]))
    w = torch.round(torch.sqrt(area * ratio)).clamp(1, width)
    h = torch.round(torch.sqrt(area / ratio)).clamp(1, height)
    top = torch.floor(draws[:, 1] * (height - h + 1))
    left = torch.floor(draws[:, 2] * (width - w + 1))
    return torch.stack([top, left, h, w], 1).long()


def _homographies(endpoints: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """[B, 8] coefficients mapping output pixels to source pixels (torchvision's convention)."""
    start = torch.tensor([[0, 0], [width - 1, 0], [width - 1, height - 1], [0, height - 1]], dtype=torch.float64)
    count = endpoints.shape[0]
    x, y = endpoints[..., 0], endpoints[..., 1]  # [B, 4]
    sx, sy = start[:, 0].expand(count, 4), start[:, 1].expand(count, 4)
    one, zero = torch.ones_like(x), torch.zeros_like(x)
    rows_x = torch.stack([x, y, one, zero, zero, zero, -sx * x, -sx * y], -1)
    rows_y = torch.stack([zero, zero, zero, x, y, one, -sy * x, -sy * y], -1)
    system = torch.stack([rows_x, rows_y], 2).reshape(count, 8, 8)
    target = torch.stack([sx, sy], 2).reshape(count, 8)
    return torch.linalg.solve(system, target)


def _perspective_grids(coefficients: torch.Tensor, height: int, width: int, dtype, device) -> torch.Tensor:
    """[B, H, W, 2] normalized sampling grids of the homographies (pixel centres, align_corners=False)."""
    a, b, c, d, e, f, g, h = coefficients.unbind(1)
    one = torch.ones_like(a)
    # rows give (u + 1) * W / 2 * w', (v + 1) * H / 2 * w' and w'; fold the normalization in
    rows = torch.stack([torch.stack([a, b, c], 1) / (0.5 * width), torch.stack([d, e, f], 1) / (0.5 * height),
                        torch.stack([g, h, one], 1)], 1)
    rows[:, :2] -= rows[:, 2:]
    ys, xs = torch.meshgrid(torch.arange(height, dtype=dtype, device=device) + 0.5,
                            torch.arange(width, dtype=dtype, device=device) + 0.5, indexing="ij")
    pixels = torch.stack([xs, ys, torch.ones_like(xs)], -1).view(1, height * width, 3)
    projected = pixels @ rows.to(dtype=dtype, device=device).transpose(1, 2)  # [B, H*W, 3]
    return (projected[..., :2] / projected[..., 2:]).view(-1, height, width, 2)


def _perspective(images: torch.Tensor, generator: torch.Generator, distortion: float) -> torch.Tensor:
    count, _, height, width = images.shape
    endpoints = perspective_endpoints(count, height, width, distortion, generator)
    grids = _perspective_grids(_homographies(endpoints, height, width), height, width, images.dtype, images.device)
    # zero padding of the image shifted by the fill value blends uncovered areas to the fill
    warped = F.grid_sample(images - _FILL, grids, mode="bilinear", padding_mode="zeros", align_corners=False)
    return warped + _FILL


def _resized_crops(images: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Bilinear resize (align_corners=False, no antialias: crops only grow) of each box to [H, W]."""
    count, _, height, width = images.shape
    dtype, device = images.dtype, images.device
    top, left, h, w = (boxes[:, i].to(dtype=dtype, device=device).view(-1, 1) for i in range(4))
    out_x = torch.arange(width, dtype=dtype, device=device).view(1, -1)
    out_y = torch.arange(height, dtype=dtype, device=device).view(1, -1)
    # source pixel of each output pixel, clamped to the box as resize clamps to the image
    src_x = torch.minimum(((out_x + 0.5) * (w / width) - 0.5).clamp(min=0), w - 1) + left
    src_y = torch.minimum(((out_y + 0.5) * (h / height) - 0.5).clamp(min=0), h - 1) + top
    u = ((src_x + 0.5) / width * 2 - 1).view(count, 1, width).expand(count, height, width)
    v = ((src_y + 0.5) / height * 2 - 1).view(count, height, 1).expand(count, height, width)
    return F.grid_sample(images, torch.stack([u, v], -1), mode="bilinear", padding_mode="border", align_corners=False)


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
    return _perspective(images, generator, distortion)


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
    if crop:
        images = _resized_crops(images, crop_boxes(images.shape[0], *images.shape[-2:], generator))
    return _perspective(images, generator, distortion)
