"""View sampling of the stylize loop: Gaussian views around an anchor, and turntable orbits.

Angles are given in degrees (as on the command line) and returned in radians (as the cameras
take them). Azimuth 0 looks from +x, elevation is toward +y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from text2mesh.errors import ConfigError

__all__ = ["Views", "sample_views", "turntable_views"]

# look-at cameras with +y up degenerate straight above or below the object
_POLE_MARGIN = 1e-3


@dataclass
class Views:
    """Camera directions.

    Attributes:
        azimuth: [N] float32, radians.
        elevation: [N] float32, radians, within (-pi/2, pi/2).
    """

    azimuth: torch.Tensor
    elevation: torch.Tensor


def _fold(azimuth: torch.Tensor, elevation: torch.Tensor) -> Views:
    """Bring elevations into [-pi/2, pi/2] without moving the camera (past a pole = other side)."""
    elevation = torch.remainder(elevation + math.pi, 2 * math.pi) - math.pi  # (-pi, pi]
    over = elevation > math.pi / 2
    under = elevation < -math.pi / 2
    flipped = over | under
    elevation = torch.where(over, math.pi - elevation, torch.where(under, -math.pi - elevation, elevation))
    azimuth = torch.where(flipped, azimuth + math.pi, azimuth)
    limit = math.pi / 2 - _POLE_MARGIN
    return Views(azimuth=torch.remainder(azimuth, 2 * math.pi), elevation=elevation.clamp(-limit, limit))


def sample_views(
    anchor: tuple[float, float], n_views: int, sigma: float, generator: torch.Generator
) -> Views:
    """Draw views from a Gaussian around the anchor, independently in azimuth and elevation.

    Args:
        anchor: (azimuth, elevation) in degrees.
        n_views: number of views N >= 1.
        sigma: standard deviation in degrees (the paper: 45, i.e. pi/4).
        generator: source of the draws (CPU generator: the same views on every device).

    Returns:
        Views with [N] azimuths and elevations in radians.
    """
    if n_views < 1:
        raise ConfigError(f"need at least one view, got {n_views}")
    if not math.isfinite(sigma) or sigma < 0:
        raise ConfigError(f"the view spread must be a finite number of degrees >= 0, got {sigma}")
    noise = torch.randn(2, n_views, generator=generator, device=generator.device).cpu()
    azimuth = math.radians(anchor[0]) + math.radians(sigma) * noise[0]
    elevation = math.radians(anchor[1]) + math.radians(sigma) * noise[1]
    return _fold(azimuth, elevation)


def turntable_views(anchor: tuple[float, float], frames: int) -> Views:
    """``frames`` views evenly spaced in azimuth, starting at the anchor, at its elevation.

    Args:
        anchor: (azimuth, elevation) in degrees.
        frames: number of frames >= 1.
    """
    if frames < 1:
        raise ConfigError(f"a turntable needs at least one frame, got {frames}")
    azimuth = math.radians(anchor[0]) + torch.arange(frames, dtype=torch.float32) * (2 * math.pi / frames)
    elevation = torch.full((frames,), math.radians(anchor[1]), dtype=torch.float32)
    return _fold(azimuth, elevation)
