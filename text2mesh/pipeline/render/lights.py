"""Light rigs for physically based shading: a few directional lights plus a uniform environment.

Lights live in VIEW space, like the spherical-harmonic light of the diffuse shading: they move
with the camera, so every view of a turntable is lit the same way relative to what it sees.
``directions`` point from the surface towards each light; ``colors`` are irradiances (linear RGB,
the radiance of a white Lambertian surface facing the light is ``color / pi``); ``ambient`` is the
radiance of a uniform environment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from text2mesh.errors import ConfigError

__all__ = ["LightRig", "check_rig", "studio_rig", "turned_rig", "STUDIO_SCALE", "TURN_YAW_DEGREES", "TURN_PITCH_DEGREES",
           "KEY_MIN_FACING"]


@dataclass
class LightRig:
    """``K`` directional lights and a uniform ambient term, in view space.

    Attributes:
        directions: ``[K, 3]`` float32 unit vectors from the surface towards each light.
        colors: ``[K, 3]`` float32 irradiance of each light (linear RGB, >= 0).
        ambient: ``[3]`` float32 radiance of the uniform environment (linear RGB, >= 0).
    """

    directions: torch.Tensor
    colors: torch.Tensor
    ambient: torch.Tensor

    @property
    def device(self) -> torch.device:
        return self.directions.device

    def to(self, device: torch.device | str) -> "LightRig":
        """The same rig with its tensors on ``device``."""
        return LightRig(self.directions.to(device), self.colors.to(device), self.ambient.to(device))

    def to_json(self) -> dict:
        """Plain lists (``{"directions": [[x, y, z], ...], "colors": ..., "ambient": [r, g, b]}``) for a run record."""
        return {"directions": self.directions.detach().cpu().tolist(), "colors": self.colors.detach().cpu().tolist(),
                "ambient": self.ambient.detach().cpu().tolist()}

    @classmethod
    def from_json(cls, data: dict) -> "LightRig":
        """The rig :meth:`to_json` wrote (float32 tensors on the CPU), checked like any rig."""
        try:
            rig = cls(*(torch.tensor(data[key], dtype=torch.float32) for key in ("directions", "colors", "ambient")))
        except (KeyError, TypeError, ValueError) as error:
            raise ConfigError(f"a light rig needs lists 'directions', 'colors' and 'ambient' ({error})") from None
        check_rig(rig)
        return rig


def check_rig(rig, device: torch.device | None = None) -> None:
    """Raise ConfigError unless ``rig`` is a well-formed :class:`LightRig` (on ``device`` when given)."""
    if not isinstance(rig, LightRig):
        raise ConfigError(f"lights must be a LightRig (see render.lights.studio_rig), got {type(rig).__name__}")
    tensors = (rig.directions, rig.colors, rig.ambient)
    if not all(isinstance(t, torch.Tensor) and t.is_floating_point() for t in tensors):
        raise ConfigError("a light rig's directions, colors and ambient must be floating-point tensors")
    count = rig.directions.shape[0] if rig.directions.dim() == 2 else -1
    if rig.directions.shape != (count, 3) or rig.colors.shape != (count, 3) or rig.ambient.shape != (3,):
        raise ConfigError(f"a light rig needs directions [K, 3], colors [K, 3] and ambient [3], got "
                          f"{list(rig.directions.shape)}, {list(rig.colors.shape)}, {list(rig.ambient.shape)}")
    if not all(torch.isfinite(t).all() for t in tensors) or (rig.colors < 0).any() or (rig.ambient < 0).any():
        raise ConfigError("a light rig's values must be finite and its colors and ambient non-negative")
    if count and (rig.directions.norm(dim=1) < 1e-6).any():
        raise ConfigError("a light rig's directions must be non-zero vectors")
    if device is not None and any(t.device != torch.device(device) for t in tensors):
        raise ConfigError(f"the light rig is on {rig.device} but the mesh on {device}; pass lights.to(device)")


# The studio rig's intensities are these ratios times STUDIO_SCALE, chosen by measurement (see studio_rig).
_KEY, _FILL, _RIM, _AMBIENT = 1.0, 0.2, 0.3, 0.05
STUDIO_SCALE = 1.85
"""Irradiance of the studio key light (each linear channel); the others are fixed fractions of it."""


def _unit(x, y, z) -> list[float]:
    length = math.sqrt(x * x + y * y + z * z)
    return [x / length, y / length, z / length]


def studio_rig() -> LightRig:
    """The fixed rig of final scores, render.png, turntables and evaluate (float32, CPU).

    * key: from the viewer's upper right front, ``normalize(1, 1, 1)`` (where the diffuse
      shading's spherical-harmonic light peaks), irradiance ``STUDIO_SCALE``;
    * fill: from the left, slightly above and in front, ``normalize(-1, 0.2, 0.5)``, 0.2 of the key;
    * rim: from behind, above and left, ``normalize(-0.3, 0.6, -1)``, 0.3 of the key, to lift
      silhouettes (it lights only surfaces turned away from the viewer, and grazing highlights);
    * ambient: a uniform environment of radiance 0.05 of the key (what metals mirror besides the
      three lights; more of it flattens the dielectrics' contrast).

    Calibration (measured; tests/pipeline/render/test_lights.py keeps it): a uv sphere of radius
    0.5 (24 rings, 48 segments, smooth normals) from 8 cameras around it at elevation 0.3 rad,
    128 px, base colour 0.8 (sRGB), roughness 0.7, metallic 0, has a mean foreground value of
    0.529 under the diffuse shading ``clamp(0.8 (0.282 + 0.489 (nx + ny + nz)), 0, 1)`` and 0.529
    under this rig (``STUDIO_SCALE`` 1.85 by bisection to 3 digits). The contrast is lower (pixel
    std 0.11 against 0.24, darkest pixel 0.27 against 0): the fill, rim and ambient light what the
    spherical-harmonic light leaves black, and the sRGB curve lifts the shadows.
    """
    return LightRig(
        directions=torch.tensor([_unit(1, 1, 1), _unit(-1, 0.2, 0.5), _unit(-0.3, 0.6, -1)], dtype=torch.float32),
        colors=torch.tensor([[_KEY] * 3, [_FILL] * 3, [_RIM] * 3], dtype=torch.float32) * STUDIO_SCALE,
        ambient=torch.full((3,), _AMBIENT * STUDIO_SCALE, dtype=torch.float32),
    )


TURN_YAW_DEGREES = 60.0
"""Half-range of the turn about the view's vertical axis (uniform)."""
TURN_PITCH_DEGREES = 30.0
"""Half-range of the turn about the view's horizontal axis (uniform)."""
KEY_MIN_FACING = 0.25
"""Least z (cosine to the view axis) of the turned key light: about 75 degrees off the viewing direction."""


def _rotation(yaw: float, pitch: float) -> torch.Tensor:
    """``R_x(pitch) @ R_y(yaw)`` in float64: a turn about the vertical (+y) axis, then the horizontal (+x)."""
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    about_y = torch.tensor([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]], dtype=torch.float64)
    about_x = torch.tensor([[1, 0, 0], [0, cp, -sp], [0, sp, cp]], dtype=torch.float64)
    return about_x @ about_y


def turned_rig(rig: LightRig, generator: torch.Generator) -> LightRig:
    """``rig`` rotated rigidly by a random turn drawn from the CPU ``generator``.

    Training draws one per iteration (the same for all views of it): a base colour that baked in
    the shading of one fixed light would be wrong under the others, so it cannot.

    The turn is ``R_x(pitch) R_y(yaw)`` about the view's axes, ``yaw ~ U(-60, 60)`` degrees and
    ``pitch ~ U(-30, 30)`` degrees. The key light (the rig's first) must keep lighting what the camera
    sees, so a draw that would move it more than about 75 degrees off the viewing direction
    (``z < KEY_MIN_FACING``) is drawn again: with the studio key at ``normalize(1, 1, 1)`` that
    rejects 29% of the box (large yaws to the right; measured over 20,000 draws), and the turned
    key ranges over azimuths (from the view axis towards +x) of -28 to 73 degrees and elevations of
    5 to 65 degrees, never below ``KEY_MIN_FACING``. Colours and the
    ambient term are kept. The draws use only ``generator``, so a seeded run repeats its lights.

    Args:
        rig: the rig to turn (its first light is the key).
        generator: a CPU ``torch.Generator``.

    Returns:
        A new :class:`LightRig` on ``rig``'s device, directions in ``rig``'s dtype.
    """
    check_rig(rig)
    key = rig.directions[0].detach().to("cpu", torch.float64) if len(rig.directions) else None
    for _ in range(1000):  # the acceptance rate is ~0.7; a bound only to never spin on a strange rig
        yaw, pitch = ((torch.rand((), generator=generator, dtype=torch.float64).item() * 2 - 1) * math.radians(limit)
                      for limit in (TURN_YAW_DEGREES, TURN_PITCH_DEGREES))
        rotation = _rotation(yaw, pitch)
        if key is None or (rotation @ key)[2] / key.norm() >= KEY_MIN_FACING:
            break
    rotation = rotation.to(rig.directions.device, rig.directions.dtype)
    return LightRig(rig.directions @ rotation.T, rig.colors, rig.ambient)
