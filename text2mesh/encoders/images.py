"""Image files as targets: the paper's image-driven stylization embeds a picture instead of a prompt."""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np
import torch
from PIL import Image, UnidentifiedImageError

from text2mesh.errors import EncoderError
from text2mesh.io.colors import as_rgb

__all__ = ["read_image_file", "encode_image_file"]


def _check_background(background: Sequence[float]) -> tuple[float, float, float]:
    values = as_rgb(background)
    if values is None:
        raise EncoderError(f"background must be three numbers in [0, 1], got {background!r}")
    return values


def read_image_file(path: str | os.PathLike, image_size: int,
                    background: Sequence[float] = (1.0, 1.0, 1.0)) -> torch.Tensor:
    """Read a PNG/JPEG file as CLIP reads pictures: composited, shortest side resized, centre-cropped.

    Args:
        path: image file of any size; transparency (RGBA, LA, palette with alpha) is composited
            onto ``background``.
        image_size: side of the square result.
        background: RGB colour in [0, 1] behind transparent pixels.

    Returns:
        [1,3,image_size,image_size] float32 tensor in [0, 1].

    Raises:
        EncoderError: the file is missing or not a readable image, or ``background`` is invalid.
    """
    background = _check_background(background)
    if not isinstance(image_size, int) or image_size < 1:
        raise EncoderError(f"image_size must be a positive integer, got {image_size!r}")
    try:
        with Image.open(path) as image:
            image.load()
            has_alpha = image.mode in ("RGBA", "LA", "PA", "RGBa", "La") or (
                image.mode == "P" and "transparency" in image.info)
            picture = image.convert("RGBA" if has_alpha else "RGB")
    except FileNotFoundError:
        raise EncoderError(f"target image {path} does not exist; check the path") from None
    except (UnidentifiedImageError, OSError, ValueError, Image.DecompressionBombError) as error:
        raise EncoderError(f"cannot read target image {path} ({type(error).__name__}); "
                           f"give a PNG or JPEG file") from None
    width, height = picture.size
    scale = image_size / min(width, height)
    size = (max(image_size, round(width * scale)), max(image_size, round(height * scale)))
    if size != picture.size:
        # PIL's bicubic resize is what CLIP's own preprocessing uses for pictures (and it
        # premultiplies alpha, so transparent pixels do not bleed their colour).
        picture = picture.resize(size, Image.Resampling.BICUBIC)
    left, top = (size[0] - image_size) // 2, (size[1] - image_size) // 2
    picture = picture.crop((left, top, left + image_size, top + image_size))
    pixels = np.asarray(picture, dtype=np.float32) / 255.0
    if has_alpha:
        # Composite in float after resizing, so the background is exactly the renders' colour.
        alpha = pixels[..., 3:]
        pixels = pixels[..., :3] * alpha + np.asarray(background, np.float32) * (1.0 - alpha)
    return torch.from_numpy(pixels.copy()).permute(2, 0, 1).unsqueeze(0).contiguous()


def encode_image_file(encoder, path: str | os.PathLike,
                      background: Sequence[float] = (1.0, 1.0, 1.0)) -> torch.Tensor:
    """Embed an image file with ``encoder`` (a :class:`~text2mesh.encoders.Encoder`).

    Args:
        encoder: the encoder whose image tower embeds the picture.
        path: PNG/JPEG file, any size; alpha is composited onto ``background``.
        background: RGB colour in [0, 1] behind transparent pixels (the renders' background).

    Returns:
        [1, D] float32 embedding on the encoder's device, not L2-normalized, without gradient.

    Raises:
        EncoderError: unreadable file or invalid background.
    """
    pixels = read_image_file(path, encoder.image_size, background)
    with torch.no_grad():
        return encoder.encode_image(pixels)
