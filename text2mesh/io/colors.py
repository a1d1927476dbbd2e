"""Vertex colour validation and the sRGB <-> linear conversions glTF needs."""

from __future__ import annotations

import numpy as np

from text2mesh.errors import MeshError

__all__ = ["GRAY", "colors_as_float", "colors_as_uint8", "as_rgb", "srgb_to_linear", "linear_to_srgb"]

GRAY = 0.5
"""Albedo of the plain (uncoloured) mesh: the colour the style field starts from, and the one shown
where a mesh has no colours."""


def colors_as_float(colors, count: int) -> np.ndarray:
    """Validate vertex colours and return them as [count, 3] float32 in [0, 1].

    Args:
        colors: [count, 3] float in [0, 1] or uint8 in [0, 255] (numpy or tensor).
        count: the number of vertices.
    """
    if hasattr(colors, "detach"):
        colors = colors.detach().cpu().numpy()
    array = np.asarray(colors)
    if array.shape != (count, 3):
        raise MeshError(f"colors must have shape [{count}, 3] (one RGB per vertex), got {list(array.shape)}")
    if array.dtype == np.uint8:
        return array.astype(np.float32) / 255.0
    if not np.issubdtype(array.dtype, np.floating):
        raise MeshError(f"colors must be float in [0, 1] or uint8, got {array.dtype}")
    if not np.isfinite(array).all():
        raise MeshError("colors contain NaN or infinite values; check what produced them")
    if array.min() < 0 or array.max() > 1:
        raise MeshError(f"colors must lie in [0, 1], got [{array.min():.3g}, {array.max():.3g}]; clip them first")
    return array.astype(np.float32)


def as_rgb(value) -> tuple[float, float, float] | None:
    """``value`` as one RGB colour (three finite numbers in [0, 1]), or None when it is not one.

    The one check of a single colour (a background); each caller words its own error.
    """
    try:
        rgb = tuple(float(v) for v in np.asarray(value, dtype=np.float64).reshape(-1))
    except (TypeError, ValueError):
        return None
    if len(rgb) != 3 or not all(np.isfinite(c) and 0.0 <= c <= 1.0 for c in rgb):
        return None
    return rgb


def colors_as_uint8(colors: np.ndarray) -> np.ndarray:
    """[V, 3] float in [0, 1] -> uint8, rounded to nearest."""
    return np.clip(np.round(np.asarray(colors, np.float64) * 255.0), 0, 255).astype(np.uint8)


def srgb_to_linear(colors: np.ndarray) -> np.ndarray:
    """sRGB-encoded [..., 3] in [0, 1] -> linear (the IEC 61966-2-1 transfer function)."""
    c = np.asarray(colors, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(colors: np.ndarray) -> np.ndarray:
    """Linear [..., 3] in [0, 1] -> sRGB-encoded."""
    c = np.clip(np.asarray(colors, np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055)
