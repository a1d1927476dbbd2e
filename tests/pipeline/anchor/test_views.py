"""Candidate views of the anchor search: the lattice, its config and its cameras."""

import math

import numpy as np
import pytest
import torch

from tests.common import DEVICES, procedural
from text2mesh.errors import ConfigError
from text2mesh.pipeline.anchor.search import AnchorConfig, AnchorResult, ViewScore, candidate_cameras, candidate_views
from text2mesh.pipeline.render.raycast import raycast_render
from text2mesh.pipeline.render.shading import render


def _unit_directions(azimuth, elevation):
    a, e = np.radians(azimuth), np.radians(elevation)
    # the documented camera convention: azimuth 0 on +x, pi/2 on +z, +y up
    return np.stack([np.cos(e) * np.cos(a), np.sin(e), np.cos(e) * np.sin(a)], -1)


def test_smoke_and_shape():
    azimuth, elevation = candidate_views(64, (-60.0, 60.0))
    assert azimuth.shape == elevation.shape == (64,)
    assert azimuth.dtype == elevation.dtype == np.float64
    assert np.all((azimuth >= 0) & (azimuth < 360))
    assert np.all((elevation >= -60) & (elevation <= 60))


def test_deterministic():
    first = candidate_views(37, (-30.0, 70.0))
    second = candidate_views(37, (-30.0, 70.0))
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])


def test_single_view_sits_at_the_band_s_area_midpoint():
    _, elevation = candidate_views(1, (0.0, 90.0))
    assert elevation[0] == pytest.approx(30.0)  # sin(30) = (sin 0 + sin 90) / 2


def test_equal_area_on_the_whole_sphere():
    azimuth, elevation = candidate_views(1000, (-90.0, 90.0))
    # A cap above elevation 30 degrees holds (1 - sin 30) / 2 = 1/4 of the sphere's area.
    assert np.mean(elevation > 30.0) == pytest.approx(0.25, abs=0.005)
    assert np.mean(elevation > 0.0) == pytest.approx(0.5, abs=0.002)
    for quarter in range(4):
        inside = (azimuth >= 90 * quarter) & (azimuth < 90 * (quarter + 1))
        assert np.mean(inside) == pytest.approx(0.25, abs=0.01)


def test_band_is_filled_in_proportion_to_area():
    _, elevation = candidate_views(600, (-20.0, 60.0))
    total = math.sin(math.radians(60)) - math.sin(math.radians(-20))
    expected = (math.sin(math.radians(60)) - math.sin(math.radians(20))) / total
    assert np.mean(elevation > 20.0) == pytest.approx(expected, abs=0.005)


def test_no_two_views_crowd_together():
    directions = _unit_directions(*candidate_views(64, (-90.0, 90.0)))
    cosines = directions @ directions.T
    np.fill_diagonal(cosines, -1)
    closest = np.degrees(np.arccos(np.clip(cosines.max(axis=1), -1, 1)))
    ideal = math.degrees(math.sqrt(4 * math.pi / 64))  # side of a square of the sphere's area / 64
    assert closest.min() > 0.5 * ideal
    assert closest.max() < 1.5 * ideal  # and none stands alone


@pytest.mark.parametrize(
    "n_views, band, views_per_batch, smoothing",
    [(0, (-60.0, 60.0), 16, 45.0), (-4, (-60.0, 60.0), 16, 45.0), (8, (30.0, -30.0), 16, 45.0),
     (8, (-100.0, 0.0), 16, 45.0), (8, (0.0, 91.0), 16, 45.0), (8, (-60.0, 60.0), 0, 45.0),
     (8, (-60.0, 60.0), 16, -1.0), (8, (-60.0, 60.0), 16, float("nan"))],
)
def test_invalid_config_raises(n_views, band, views_per_batch, smoothing):
    with pytest.raises(ConfigError):
        AnchorConfig(n_views=n_views, elevation_band=band, views_per_batch=views_per_batch, smoothing=smoothing)


def test_zero_views_message_names_the_flag():
    with pytest.raises(ConfigError, match="--views"):
        candidate_views(0, (-60.0, 60.0))


def test_cameras_sit_at_the_lattice_directions_and_look_at_the_origin():
    azimuth, elevation = candidate_views(16, (-60.0, 60.0))
    cameras = candidate_cameras(azimuth, elevation)
    assert len(cameras) == 16
    np.testing.assert_allclose(cameras.eye.numpy(), 2.0 * _unit_directions(azimuth, elevation), atol=1e-5)
    origin = cameras.world_to_view_points(torch.zeros(1, 3))
    np.testing.assert_allclose(origin[:, 0].numpy(), np.tile([0.0, 0.0, -2.0], (16, 1)), atol=1e-5)


@pytest.mark.parametrize("device", DEVICES)
def test_candidate_views_render_alike_in_open3d_and_the_rasterizer(device):
    vertices, faces = procedural.torus()
    azimuth, elevation = candidate_views(6, (-60.0, 60.0))
    cameras = candidate_cameras(azimuth, elevation)
    reference = raycast_render(vertices, faces, cameras, 64)
    ours = render(torch.from_numpy(vertices).to(device), torch.from_numpy(faces).to(device), cameras.to(device), 64)
    agree = (ours.mask.cpu() == reference.mask).float().mean()
    assert agree > 0.99
    both = ours.mask.cpu() & reference.mask
    difference = (ours.image.cpu() - reference.image).abs()[both]
    assert difference.mean() < 0.02


def test_result_top_and_json():
    views = [ViewScore(10.0, 5.0, 0.9, 0.8), ViewScore(200.0, -5.0, 0.5, 0.6), ViewScore(90.0, 0.0, 0.1, 0.2)]
    result = AnchorResult(10.0, 5.0, 0.9, views, spread=0.6)
    assert result.top(2) == views[:2]
    assert result.top(10) == views
    assert result.to_json(2) == {
        "azimuth": 10.0, "elevation": 5.0, "score": 0.9, "spread": 0.6, "flat": False,
        "top": [{"azimuth": 10.0, "elevation": 5.0, "score": 0.9, "neighbourhood": 0.8},
                {"azimuth": 200.0, "elevation": -5.0, "score": 0.5, "neighbourhood": 0.6}],
    }
    with pytest.raises(ConfigError):
        result.top(-1)
