"""Perspective cameras that look at the origin, batched over views.

Conventions (those of the Text2Mesh reference code): world +y is up; a camera at azimuth ``a``,
elevation ``e`` and distance ``d`` sits at ``d * (cos(e) cos(a), sin(e), cos(e) sin(a))``, so
azimuth 0 is on +x and azimuth pi/2 on +z. View space is right-handed with the camera at the
origin looking down -z, +x to the right of the image and +y to its top. Images are square; the
field of view is vertical (and, the image being square, horizontal too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from text2mesh.errors import ConfigError

__all__ = ["view_direction", "cameras_from_degrees", "Cameras", "look_at_cameras", "fit_in_view", "PREVIEW_MARGIN"]


@dataclass(frozen=True)
class Cameras:
    """A batch of ``B`` pinhole cameras.

    Attributes:
        world_to_view: ``[B, 4, 4]`` float32, rigid transform from world to view space.
        fov: ``[B]`` float32, vertical field of view in radians.
        eye: ``[B, 3]`` float32, camera centres in world space.
    """

    world_to_view: torch.Tensor
    fov: torch.Tensor
    eye: torch.Tensor

    def __len__(self) -> int:
        return self.world_to_view.shape[0]

    @property
    def device(self) -> torch.device:
        return self.world_to_view.device

    def to(self, device: torch.device | str) -> "Cameras":
        """The same cameras with their tensors on ``device``."""
        return Cameras(self.world_to_view.to(device), self.fov.to(device), self.eye.to(device))

    def world_to_view_points(self, points: torch.Tensor) -> torch.Tensor:
        """Transform points into each camera's view space.

        Args:
            points: ``[V, 3]`` (shared by all views) or ``[B, V, 3]`` float points in world space.

        Returns:
            ``[B, V, 3]`` view-space points in the dtype of ``points`` (visible points have z < 0).
        """
        matrix = self.world_to_view.to(points.dtype)
        rotation, translation = matrix[:, :3, :3], matrix[:, :3, 3]
        if points.dim() == 2:
            return torch.einsum("vj,bij->bvi", points, rotation) + translation[:, None]
        return torch.einsum("bvj,bij->bvi", points, rotation) + translation[:, None]

    def pixel_rays(self, image_size: int) -> torch.Tensor:
        """View-space directions through the pixel centres, scaled so that their z is -1.

        Because z = -1, a point ``t * direction`` lies at depth ``t`` (the distance along the
        optical axis), which is the depth every renderer here reports.

        Args:
            image_size: side ``S`` of the square image in pixels.

        Returns:
            ``[B, S, S, 3]`` float32 directions; row 0 is the top of the image.
        """
        tan_half = torch.tan(self.fov.float() / 2)  # [B]
        centres = (torch.arange(image_size, dtype=torch.float32, device=self.device) + 0.5) * (2.0 / image_size) - 1
        x = centres[None, None, :] * tan_half[:, None, None]
        y = -centres[None, :, None] * tan_half[:, None, None]
        x, y = torch.broadcast_tensors(x, y)
        return torch.stack([x, y, -torch.ones_like(x)], -1)


def _as_angles(value, name: str, device) -> torch.Tensor:
    tensor = torch.as_tensor(value, dtype=torch.float32, device=device).reshape(-1)
    if tensor.numel() == 0:
        raise ConfigError(f"{name}: no angles given; pass at least one angle in radians")
    if not torch.isfinite(tensor).all():
        raise ConfigError(f"{name}: angles must be finite numbers (radians)")
    return tensor


def look_at_cameras(azimuth, elevation, distance: float = 2.0, fov: float = math.pi / 3, device=None) -> Cameras:
    """Cameras on a sphere around the origin, looking at it, +y up.

    Args:
        azimuth: float, list of floats or ``[B]`` tensor, radians; 0 puts the camera on +x,
            pi/2 on +z. A single value is broadcast against ``elevation``.
        elevation: float, list or ``[B]`` tensor, radians above the xz-plane (pi/2 = from above).
        distance: distance of the cameras from the origin (> 0).
        fov: vertical field of view in radians, in (0, pi).
        device: torch device of the returned tensors (default: that of a tensor argument, else CPU).

    Returns:
        :class:`Cameras` with ``B = max(len(azimuth), len(elevation))`` views.

    Raises:
        ConfigError: on mismatched lengths, non-finite angles or an invalid distance or fov.
    """
    if device is None:
        device = next((v.device for v in (azimuth, elevation) if isinstance(v, torch.Tensor)), torch.device("cpu"))
    azimuth = _as_angles(azimuth, "azimuth", device)
    elevation = _as_angles(elevation, "elevation", device)
    if len(azimuth) != len(elevation) and 1 not in (len(azimuth), len(elevation)):
        raise ConfigError(
            f"azimuth has {len(azimuth)} values but elevation {len(elevation)}; give one of each per view")
    if not (math.isfinite(distance) and distance > 0):
        raise ConfigError(f"camera distance must be a positive number, got {distance}")
    if not (0 < fov < math.pi):
        raise ConfigError(f"field of view must be in (0, pi) radians, got {fov}")
    azimuth, elevation = torch.broadcast_tensors(azimuth, elevation)
    eye = distance * view_direction(azimuth, elevation)
    forward = -eye / distance
    # forward x (0, 1, 0), normalised, in closed form: well defined even when looking straight down.
    right = torch.stack([torch.sin(azimuth), torch.zeros_like(azimuth), -torch.cos(azimuth)], -1)
    up = torch.linalg.cross(right, forward)
    rotation = torch.stack([right, up, -forward], 1)  # rows: view axes in world coordinates
    matrix = torch.zeros(len(eye), 4, 4, dtype=torch.float32, device=device)
    matrix[:, :3, :3] = rotation
    matrix[:, :3, 3] = -torch.einsum("bij,bj->bi", rotation, eye)
    matrix[:, 3, 3] = 1
    return Cameras(matrix, torch.full((len(eye),), float(fov), device=device), eye)


def view_direction(azimuth: torch.Tensor, elevation: torch.Tensor) -> torch.Tensor:
    """``[..., 3]`` unit vectors from the origin towards cameras at these angles.

    Args:
        azimuth: float tensor, radians, 0 on +x, turning towards +z.
        elevation: float tensor of the same shape, radians, positive towards +y.
    """
    cos_e = torch.cos(elevation)
    return torch.stack([cos_e * torch.cos(azimuth), torch.sin(elevation), cos_e * torch.sin(azimuth)], -1)


def cameras_from_degrees(azimuth, elevation, distance: float = 2.0, *, device=None) -> Cameras:
    """:func:`look_at_cameras` with the angles in degrees (sequences of floats, or arrays, of one length)."""
    radians = [torch.deg2rad(torch.as_tensor(values, dtype=torch.float64)).float() for values in (azimuth, elevation)]
    return look_at_cameras(*radians, distance, device=device)


PREVIEW_MARGIN = 0.1
"""Fraction of the view left free around a preview (render.png, the turntable, the viewer's screenshots)."""


def fit_in_view(vertices: torch.Tensor, margin: float = PREVIEW_MARGIN) -> torch.Tensor:
    """Vertices framed for a preview: their bounding box's centre at the origin, their bounding
    sphere about it of radius ``1 - margin``.

    With the default camera (distance 2, field of view pi/3) the unit sphere just fills the view,
    so the result is seen whole, centred and with a margin from any direction, whatever the
    mesh's aspect ratio (the stylize frame centres the vertex mean instead, which puts a tall or
    lopsided mesh off-centre and touching the border).

    Args:
        vertices: [V, 3] float.
        margin: in [0, 1).

    Returns:
        [V, 3] float, same dtype and device.
    """
    low, high = vertices.min(dim=0).values, vertices.max(dim=0).values
    centred = vertices - (low + high) / 2
    radius = centred.norm(dim=1).max().clamp_min(torch.finfo(vertices.dtype).tiny)
    return centred * ((1 - margin) / radius)
