"""View sampling of the stylize loop (text2mesh.pipeline.views)."""

import math

import pytest
import torch

from text2mesh.errors import ConfigError
from text2mesh.pipeline.views import sample_views, turntable_views


def _eye(views):
    e, a = views.elevation.double(), views.azimuth.double()
    return torch.stack([e.cos() * a.cos(), e.sin(), e.cos() * a.sin()], -1)


def test_gaussian_around_the_anchor():
    views = sample_views((30.0, 10.0), 20000, 5.0, torch.Generator().manual_seed(0))
    assert views.azimuth.shape == views.elevation.shape == (20000,)
    assert math.degrees(views.azimuth.mean()) == pytest.approx(30.0, abs=0.2)
    assert math.degrees(views.elevation.mean()) == pytest.approx(10.0, abs=0.2)
    assert math.degrees(views.azimuth.std()) == pytest.approx(5.0, rel=0.03)
    assert math.degrees(views.elevation.std()) == pytest.approx(5.0, rel=0.03)


def test_paper_spread_keeps_cameras_valid_and_in_place():
    generator = torch.Generator().manual_seed(1)
    views = sample_views((0.0, 80.0), 5000, 45.0, generator)
    assert views.elevation.abs().max() < math.pi / 2 and (views.azimuth >= 0).all()
    # folding elevations past a pole must not move the camera
    raw = torch.randn(2, 5000, generator=torch.Generator().manual_seed(1), dtype=torch.float32)
    unfolded_azimuth = math.radians(0.0) + math.radians(45.0) * raw[0]
    unfolded_elevation = math.radians(80.0) + math.radians(45.0) * raw[1]
    expected = torch.stack([unfolded_elevation.double().cos() * unfolded_azimuth.double().cos(),
                            unfolded_elevation.double().sin(),
                            unfolded_elevation.double().cos() * unfolded_azimuth.double().sin()], -1)
    close = (unfolded_elevation.abs() - math.pi / 2).abs() > 0.01  # away from the pole margin
    torch.testing.assert_close(_eye(views)[close], expected[close], atol=1e-5, rtol=0)


def test_seeded():
    a = sample_views((0.0, 0.0), 5, 45.0, torch.Generator().manual_seed(3))
    b = sample_views((0.0, 0.0), 5, 45.0, torch.Generator().manual_seed(3))
    assert torch.equal(a.azimuth, b.azimuth) and torch.equal(a.elevation, b.elevation)


def test_turntable_is_evenly_spaced_from_the_anchor():
    views = turntable_views((90.0, 20.0), 8)
    steps = torch.diff(torch.rad2deg(views.azimuth)) % 360
    torch.testing.assert_close(steps, torch.full((7,), 45.0), atol=1e-4, rtol=0)
    assert math.degrees(views.azimuth[0]) == pytest.approx(90.0, abs=1e-4)
    assert torch.allclose(torch.rad2deg(views.elevation), torch.full((8,), 20.0))


def test_errors():
    with pytest.raises(ConfigError):
        sample_views((0.0, 0.0), 0, 45.0, torch.Generator())
    with pytest.raises(ConfigError):
        sample_views((0.0, 0.0), 3, -1.0, torch.Generator())
    with pytest.raises(ConfigError):
        turntable_views((0.0, 0.0), 0)
