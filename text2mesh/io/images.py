"""Images out: float or uint8 arrays written as PNG and GIF, atomically, and tiles laid out as a sheet."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

from text2mesh.io.files import atomic_write

__all__ = ["to_uint8", "save_png", "save_gif", "tile_sheet"]


def to_uint8(image) -> np.ndarray:
    """``image`` (a tensor or array, float in [0, 1] or uint8) as uint8, rounded and clipped."""
    array = image.detach().cpu().numpy() if isinstance(image, torch.Tensor) else np.asarray(image)
    if array.dtype == np.uint8:
        return array
    return np.round(np.clip(array, 0, 1) * 255).astype(np.uint8)


def save_png(path: str | os.PathLike, image) -> Path:
    """Write an [H, W, 3] image (float in [0, 1], or uint8) as PNG, atomically; parents are created.

    Returns:
        The path written.
    """
    with atomic_write(path) as stream:
        Image.fromarray(to_uint8(image)).save(stream, format="PNG")
    return Path(path)


def save_gif(path: str | os.PathLike, frames, seconds_per_frame: float = 0.1) -> None:
    """Write [N, H, W, 3] float frames in [0, 1] as a looping GIF, atomically."""
    images = [Image.fromarray(frame) for frame in to_uint8(frames)]
    with atomic_write(path) as stream:
        images[0].save(stream, format="GIF", save_all=True, append_images=images[1:],
                       duration=round(seconds_per_frame * 1000), loop=0)


def tile_sheet(tiles, label_height: int) -> tuple[Image.Image, ImageDraw.ImageDraw, list[tuple[int, int]]]:
    """Lay square tiles out in a near-square grid on white, each with a free band below it for a label.

    Args:
        tiles: [N, S, S, 3] images (float in [0, 1], or uint8), in reading order.
        label_height: height in pixels of the band under each tile.

    Returns:
        The sheet (RGB), a drawing context on it, and each tile's top-left corner ``(x, y)``.
    """
    tiles = to_uint8(tiles)
    count, size = len(tiles), tiles.shape[1]
    columns = math.ceil(math.sqrt(count))
    rows = math.ceil(count / columns)
    sheet = Image.new("RGB", (columns * size, rows * (size + label_height)), (255, 255, 255))
    corners = [((index % columns) * size, (index // columns) * (size + label_height)) for index in range(count)]
    for tile, corner in zip(tiles, corners):
        sheet.paste(Image.fromarray(tile), corner)
    return sheet, ImageDraw.Draw(sheet), corners
