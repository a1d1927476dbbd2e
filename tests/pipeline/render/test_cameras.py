import math

import pytest
import torch

from tests.common import DEVICES
from text2mesh.errors import ConfigError
from text2mesh.pipeline.render.cameras import Cameras, look_at_cameras


@pytest.mark.parametrize("device", DEVICES)
def test_shapes_and_device(device):
    cameras = look_at_cameras([0.0, 1.0, 2.0], [0.1, 0.2, 0.3], device=device)
    assert isinstance(cameras, Cameras) and len(cameras) == 3
    assert cameras.world_to_view.shape == (3, 4, 4) and cameras.eye.shape == (3, 3) and cameras.fov.shape == (3,)
    assert cameras.world_to_view.dtype == torch.float32
    assert cameras.device.type == device


def test_reference_convention_eye_positions():
    cameras = look_at_cameras([0.0, math.pi / 2, 0.3], [0.0, 0.0, math.pi / 2], distance=2.0)
    expected = torch.tensor([[2.0, 0, 0], [0, 0, 2.0], [0, 2.0, 0]])
    torch.testing.assert_close(cameras.eye, expected, atol=1e-6, rtol=0)
    elev, azim = 0.4, 1.1
    eye = look_at_cameras(azim, elev, distance=3.0).eye[0]
    formula = 3.0 * torch.tensor([math.cos(elev) * math.cos(azim), math.sin(elev), math.cos(elev) * math.sin(azim)])
    torch.testing.assert_close(eye, formula)


def test_defaults_are_the_reference_camera():
    cameras = look_at_cameras(0.0, 0.0)
    assert cameras.eye[0].norm().item() == pytest.approx(2.0)
    assert cameras.fov[0].item() == pytest.approx(math.pi / 3)


def test_view_transform_is_a_look_at_with_y_up():
    cameras = look_at_cameras(torch.linspace(0, 6, 7), torch.linspace(-1.2, 1.2, 7), distance=2.5)
    rotation = cameras.world_to_view[:, :3, :3]
    torch.testing.assert_close(rotation @ rotation.transpose(1, 2), torch.eye(3).expand(7, 3, 3), atol=1e-6, rtol=0)
    assert torch.allclose(torch.linalg.det(rotation), torch.ones(7), atol=1e-6)
    # The eye maps to the view origin, the world origin straight ahead at depth = distance.
    eye_in_view = cameras.world_to_view_points(cameras.eye[:, None])
    torch.testing.assert_close(eye_in_view, torch.zeros(7, 1, 3), atol=1e-5, rtol=0)
    origin = cameras.world_to_view_points(torch.zeros(1, 3))
    torch.testing.assert_close(origin[:, 0], torch.tensor([0, 0, -2.5]).expand(7, 3), atol=1e-5, rtol=0)
    # World +y shows as image up (view +y) from every camera that is not looking straight down.
    above = cameras.world_to_view_points(torch.tensor([[0.0, 0.5, 0.0]]))
    assert (above[:, 0, 1] > 0).all()


def test_image_right_from_azimuth_zero_is_minus_z():
    # A camera on +x looking at the origin with +y up has world -z on its right.
    cameras = look_at_cameras(0.0, 0.0)
    points = cameras.world_to_view_points(torch.tensor([[0.0, 0.0, -0.3], [0.0, 0.0, 0.3]]))
    assert points[0, 0, 0] > 0 > points[0, 1, 0]


def test_straight_down_is_finite():
    cameras = look_at_cameras([0.0, 2.0], [math.pi / 2, -math.pi / 2])
    assert torch.isfinite(cameras.world_to_view).all()
    origin = cameras.world_to_view_points(torch.zeros(1, 3))
    torch.testing.assert_close(origin[:, 0, 2], torch.tensor([-2.0, -2.0]), atol=1e-5, rtol=0)


def test_broadcast_and_tensor_inputs():
    cameras = look_at_cameras(torch.tensor([0.0, 1.0, 2.0]), 0.5)
    assert len(cameras) == 3
    assert torch.allclose(cameras.eye[:, 1], torch.full((3,), 2 * math.sin(0.5)))


def test_pixel_rays_pass_through_pixel_centres():
    cameras = look_at_cameras(0.0, 0.0, fov=math.pi / 2)
    rays = cameras.pixel_rays(3)
    assert rays.shape == (1, 3, 3, 3)
    torch.testing.assert_close(rays[0, 1, 1], torch.tensor([0.0, 0.0, -1.0]))
    # tan(pi/4) = 1: the top-left centre sits 2/3 of the way to the image corner.
    torch.testing.assert_close(rays[0, 0, 0], torch.tensor([-2 / 3, 2 / 3, -1.0]))


def test_to_device_roundtrip():
    cameras = look_at_cameras([0.0, 1.0], [0.0, 0.5]).to("cpu")
    assert cameras.device.type == "cpu"


@pytest.mark.parametrize(
    "kwargs",
    [dict(azimuth=[0.0, 1.0], elevation=[0.0, 1.0, 2.0]), dict(azimuth=[], elevation=0.0),
     dict(azimuth=float("nan"), elevation=0.0), dict(azimuth=0.0, elevation=0.0, distance=0.0),
     dict(azimuth=0.0, elevation=0.0, fov=math.pi), dict(azimuth=0.0, elevation=0.0, fov=0.0)])
def test_invalid_inputs_raise(kwargs):
    with pytest.raises(ConfigError):
        look_at_cameras(**kwargs)
