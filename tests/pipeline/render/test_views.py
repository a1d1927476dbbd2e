"""View sampling of the stylize loop (text2mesh.pipeline.render.views)."""

import math

import pytest
import torch

from text2mesh.errors import ConfigError
from text2mesh.pipeline.render.views import sample_views, turntable_views


def _eye(views):
    e, a = views.elevation.double(), views.azimuth.double()
    return torch.stack([e.cos() * a.cos(), e.sin(), e.cos() * a.sin()], -1)


def test_view_zero_is_the_anchor_and_the_others_follow_the_reference_spreads():
    # the reference's rule with std 4: elevation ~ N(anchor, (pi/4)^2), azimuth ~ N(anchor, (pi/2)^2)
    views = sample_views((30.0, 10.0), 20001, (45.0, 90.0), torch.Generator().manual_seed(0))
    assert views.azimuth.shape == views.elevation.shape == (20001,)
    assert math.degrees(views.azimuth[0]) == pytest.approx(30.0, abs=1e-4)
    assert math.degrees(views.elevation[0]) == pytest.approx(10.0, abs=1e-4)
    # compare the drawn cameras with the unfolded normal draws written out here
    raw = torch.randn(2, 20000, generator=torch.Generator().manual_seed(0))
    elevation = math.radians(10.0) + math.radians(45.0) * raw[0].double()
    azimuth = math.radians(30.0) + math.radians(90.0) * raw[1].double()
    assert math.degrees(elevation.std()) == pytest.approx(45.0, rel=0.03)
    assert math.degrees(azimuth.std()) == pytest.approx(90.0, rel=0.03)
    expected = torch.stack([elevation.cos() * azimuth.cos(), elevation.sin(), elevation.cos() * azimuth.sin()], -1)
    away_from_poles = (elevation.abs() - math.pi / 2).abs() > 0.01
    torch.testing.assert_close(_eye(views)[1:][away_from_poles], expected[away_from_poles], atol=1e-5, rtol=0)


def test_small_spread_statistics():
    views = sample_views((90.0, 10.0), 20001, (5.0, 8.0), torch.Generator().manual_seed(2))
    azimuth, elevation = torch.rad2deg(views.azimuth[1:]), torch.rad2deg(views.elevation[1:])
    assert azimuth.mean().item() == pytest.approx(90.0, abs=0.2)
    assert elevation.mean().item() == pytest.approx(10.0, abs=0.2)
    assert azimuth.std().item() == pytest.approx(8.0, rel=0.03)
    assert elevation.std().item() == pytest.approx(5.0, rel=0.03)


def test_cameras_stay_valid_near_a_pole():
    views = sample_views((0.0, 80.0), 5000, (45.0, 90.0), torch.Generator().manual_seed(1))
    assert views.elevation.abs().max() < math.pi / 2 and (views.azimuth >= 0).all()


def test_one_view_is_the_anchor_alone():
    views = sample_views((12.0, -20.0), 1, (45.0, 90.0), torch.Generator().manual_seed(0))
    assert views.azimuth.shape == (1,)
    assert math.degrees(views.azimuth[0]) == pytest.approx(12.0, abs=1e-4)
    assert math.degrees(views.elevation[0]) == pytest.approx(-20.0, abs=1e-4)


def test_seeded():
    a = sample_views((0.0, 0.0), 5, (45.0, 90.0), torch.Generator().manual_seed(3))
    b = sample_views((0.0, 0.0), 5, (45.0, 90.0), torch.Generator().manual_seed(3))
    assert torch.equal(a.azimuth, b.azimuth) and torch.equal(a.elevation, b.elevation)


def test_turntable_is_evenly_spaced_from_the_anchor():
    views = turntable_views((90.0, 20.0), 8)
    steps = torch.diff(torch.rad2deg(views.azimuth)) % 360
    torch.testing.assert_close(steps, torch.full((7,), 45.0), atol=1e-4, rtol=0)
    assert math.degrees(views.azimuth[0]) == pytest.approx(90.0, abs=1e-4)
    assert torch.allclose(torch.rad2deg(views.elevation), torch.full((8,), 20.0))


def test_errors():
    with pytest.raises(ConfigError):
        sample_views((0.0, 0.0), 0, (45.0, 90.0), torch.Generator())
    with pytest.raises(ConfigError):
        sample_views((0.0, 0.0), 3, (-1.0, 90.0), torch.Generator())
    with pytest.raises(ConfigError):
        sample_views((0.0, 0.0), 3, (45.0, float("nan")), torch.Generator())
    with pytest.raises(ConfigError):
        turntable_views((0.0, 0.0), 0)
