"""Differentiable image augmentations (the paper's global and local views).

:func:`augment_views` is the stylize loop's: one draw for the whole batch of views, as the
reference implementation applies each torchvision transform to its batch of renders. A draw is a
random resized crop keeping a fixed fraction of the area (1: the whole image), then with
probability 0.8 a random perspective warp (distortion 0.5, white fill).

:func:`global_augment` and :func:`local_augment` draw a different set per image (the demo
encoder's training data uses them):

* global: a random perspective warp of the whole render (distortion 0.5, always applied);
* local: a random crop of 10% of the image area, resized back to full size, then the same
  random perspective warp.

The parameters follow the distributions of torchvision's ``v2.RandomPerspective`` (each corner
moves inward by up to ``distortion`` x half a side) and ``v2.RandomResizedCrop`` (area fraction
0.1, aspect ratio log-uniform in [3/4, 4/3]); they are drawn here from a ``torch.Generator``, a
different set per image, so a seeded generator gives the same augmentations on every device.
They are applied with torchvision's own kernels (``v2.functional.perspective`` and
``resized_crop``), a shared draw to the whole batch in one call. Areas a warp uncovers are filled
with white, the renderer's background.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torchvision.transforms.v2 import functional as TF

from text2mesh.errors import ConfigError

__all__ = ["AugmentDraw", "augment_views", "global_augment", "local_augment", "DISTORTION", "CROP_AREA",
           "PERSPECTIVE_PROBABILITY"]

DISTORTION = 0.5
"""Perspective distortion scale: each corner moves by up to this fraction of half the image side."""

CROP_AREA = 0.1
"""Fraction of the image area kept by the local crop."""

PERSPECTIVE_PROBABILITY = 0.8
"""Probability that a draw of :func:`augment_views` warps its images (torchvision's ``p``)."""

_CROP_RATIO = (3 / 4, 4 / 3)
_CROP_TRIES = 10  # torchvision's attempts before it falls back to a central crop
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


def _corners(height: int, width: int) -> torch.Tensor:
    """[4, 2] float64 (x, y) pixel corners: top-left, top-right, bottom-right, bottom-left."""
    return torch.tensor([[0, 0], [width - 1, 0], [width - 1, height - 1], [0, height - 1]], dtype=torch.float64)


def perspective_endpoints(count: int, height: int, width: int, distortion: float,
                          generator: torch.Generator) -> torch.Tensor:
    """Where the corners (top-left, top-right, bottom-right, bottom-left) of each image go.

    Returns:
        [count, 4, 2] float64 integer-valued (x, y) pixel positions.
    """
    dx, dy = int(distortion * (width // 2)), int(distortion * (height // 2))
    # integers uniform in [0, d] inward from each corner, as RandomPerspective draws them
    inward = torch.floor(_uniform((count, 4, 2), generator) * torch.tensor([dx + 1, dy + 1], dtype=torch.float64))
    corner = _corners(height, width)
    direction = torch.tensor([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=torch.float64)
    return corner + direction * inward


def crop_boxes(count: int, height: int, width: int, generator: torch.Generator,
               area_fraction: float = CROP_AREA) -> torch.Tensor:
    """Crops of ``area_fraction`` of the image with aspect ratio in [3/4, 4/3].

    Returns:
        [count, 4] int64 rows (top, left, crop height, crop width).
    """
    area = area_fraction * height * width
    draws = _uniform((count, 3), generator)
    ratio = torch.exp(math.log(_CROP_RATIO[0]) + draws[:, 0] * math.log(_CROP_RATIO[1] / _CROP_RATIO[0]))
    w = torch.round(torch.sqrt(area * ratio)).clamp(1, width)
    h = torch.round(torch.sqrt(area / ratio)).clamp(1, height)
    top = torch.floor(draws[:, 1] * (height - h + 1))
    left = torch.floor(draws[:, 2] * (width - w + 1))
    return torch.stack([top, left, h, w], 1).long()


def _warp(images: torch.Tensor, endpoints: torch.Tensor) -> torch.Tensor:
    """Warp every image of the batch by the corners' ``endpoints`` [4, 2] (torchvision's kernel)."""
    height, width = images.shape[-2:]
    start = _corners(height, width).long().tolist()
    # torchvision's fill weights the image by its coverage twice at the border; warping (image -
    # fill) with zero fill, then adding the fill, blends a border pixel once and leaves the
    # uncovered area exactly white
    return TF.perspective(images - _FILL, start, endpoints.long().tolist()) + _FILL


def _perspective(images: torch.Tensor, generator: torch.Generator, distortion: float) -> torch.Tensor:
    """A different warp per image."""
    count, _, height, width = images.shape
    endpoints = perspective_endpoints(count, height, width, distortion, generator)
    return torch.stack([_warp(image, corners) for image, corners in zip(images, endpoints)])


def _resized_crop(images: torch.Tensor, box) -> torch.Tensor:
    """The (top, left, height, width) ``box`` of every image, resized back to the images' size
    (bilinear, no antialias: a crop only grows)."""
    return TF.resized_crop(images, *(int(v) for v in box), list(images.shape[-2:]), antialias=False)


def _shared_crop_box(height: int, width: int, area_fraction: float, generator: torch.Generator) -> list[int]:
    """One crop of ``area_fraction`` of the image, drawn as torchvision's RandomResizedCrop with
    ``scale=(f, f)`` draws it: up to 10 aspect ratios, then the whole image (the central crop
    of an in-range ratio, which is the whole of a square image).

    Returns:
        [top, left, crop height, crop width].
    """
    area = area_fraction * height * width
    log_low, log_high = math.log(_CROP_RATIO[0]), math.log(_CROP_RATIO[1])
    for _ in range(_CROP_TRIES):
        ratio = math.exp(log_low + float(_uniform((), generator)) * (log_high - log_low))
        w, h = round(math.sqrt(area * ratio)), round(math.sqrt(area / ratio))
        if 0 < w <= width and 0 < h <= height:
            top = int(float(_uniform((), generator)) * (height - h + 1))
            left = int(float(_uniform((), generator)) * (width - w + 1))
            return [top, left, h, w]
    # torchvision's fallback: the largest central crop whose ratio is in range
    in_ratio = width / height
    if in_ratio < _CROP_RATIO[0]:
        w, h = width, round(width / _CROP_RATIO[0])
    elif in_ratio > _CROP_RATIO[1]:
        w, h = round(height * _CROP_RATIO[1]), height
    else:
        w, h = width, height
    return [(height - h) // 2, (width - w) // 2, h, w]


@dataclass(frozen=True)
class AugmentDraw:
    """The parameters of one draw of :func:`augment_views`, shared by every image of the batch.

    Attributes:
        crop: (top, left, height, width) in pixels; the whole image when nothing is cropped.
        warped: whether the perspective warp was applied.
        endpoints: [4, 2] float64 where the corners go (identity corners when not warped).
    """

    crop: tuple[int, int, int, int]
    warped: bool
    endpoints: torch.Tensor


def augment_views(images: torch.Tensor, generator: torch.Generator, crop_scale: float = 1.0,
                  distortion: float = DISTORTION,
                  probability: float = PERSPECTIVE_PROBABILITY) -> tuple[torch.Tensor, AugmentDraw]:
    """One augmentation draw applied to every image: a crop, resized back, then maybe a warp.

    Args:
        images: [B, 3, H, W] float, values in [0, 1]; may require grad.
        generator: the source of the random parameters (any device).
        crop_scale: fraction of the area the crop keeps, in (0, 1]; 1 keeps the whole image.
        distortion: corner displacement as a fraction of half the image side.
        probability: chance that the perspective warp is applied.

    Returns:
        ([B, 3, H, W] augmented images, differentiable w.r.t. ``images``; the draw).
    """
    _check(images, generator)
    if not (math.isfinite(crop_scale) and 0 < crop_scale <= 1):
        raise ConfigError(f"the crop must keep a fraction of the area in (0, 1], got {crop_scale!r}")
    height, width = images.shape[-2:]
    box = _shared_crop_box(height, width, crop_scale, generator)
    if box != [0, 0, height, width]:
        images = _resized_crop(images, box)
    warped = bool(_uniform((), generator) < probability)
    corners = _corners(height, width)
    if warped:
        corners = perspective_endpoints(1, height, width, distortion, generator)[0]
        images = _warp(images, corners)
    return images, AugmentDraw(tuple(box), warped, corners)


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
        boxes = crop_boxes(images.shape[0], *images.shape[-2:], generator)
        images = torch.stack([_resized_crop(image, box) for image, box in zip(images, boxes)])
    return _perspective(images, generator, distortion)
