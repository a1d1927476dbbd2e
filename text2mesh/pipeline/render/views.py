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
    anchor: tuple[float, float], n_views: int, sigma: tuple[float, float], generator: torch.Generator
) -> Views:
    """View 0 is the anchor; views 1..N-1 are drawn from a Gaussian around it.

    This is the reference implementation's rule: with its ``std`` of 4, elevation
    ~ N(anchor, (pi/4)^2) and azimuth ~ N(anchor, (pi/2)^2), independently.

    Args:
        anchor: (azimuth, elevation) in degrees.
        n_views: number of views N >= 1.
        sigma: (elevation, azimuth) standard deviations in degrees (the reference: 45, 90).
        generator: source of the draws (CPU generator: the same views on every device).

    Returns:
        Views with [N] azimuths and elevations in radians (past a pole folded onto the same camera).
    """
    if n_views < 1:
        raise ConfigError(f"need at least one view, got {n_views}")
    sigma = tuple(float(s) for s in sigma)
    if len(sigma) != 2 or not all(math.isfinite(s) and s >= 0 for s in sigma):
        raise ConfigError(f"the view spread must be two finite numbers of degrees >= 0 (elevation, azimuth), got {sigma}")
    noise = torch.randn(2, n_views - 1, generator=generator, device=generator.device).cpu()
    zero = torch.zeros(1)
    elevation = math.radians(anchor[1]) + math.radians(sigma[0]) * torch.cat([zero, noise[0]])
    azimuth = math.radians(anchor[0]) + math.radians(sigma[1]) * torch.cat([zero, noise[1]])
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
