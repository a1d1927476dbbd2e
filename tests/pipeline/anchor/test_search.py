"""The anchor search with the built-in demo encoder: real renders, a real ONNX export and session."""

import dataclasses

import numpy as np
import pytest
import torch

from tests.common import procedural
from tests.pipeline.anchor.anchor_meshes import angle_between, bumpy_on_one_side, direction, striped_on_one_side
from text2mesh.encoders import load_encoder
from text2mesh.errors import ConfigError, MeshError
from text2mesh.io import mesh_from_arrays
from text2mesh.pipeline.anchor.search import FLAT_SPREAD, AnchorConfig, candidate_cameras, flat_warning, search_anchor
from text2mesh.pipeline.render.raycast import raycast_render


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    with pytest.MonkeyPatch.context() as patch:
        root = tmp_path_factory.mktemp("onnx-cache")
        patch.setenv("TEXT2MESH_CACHE", str(root))
        yield root


@pytest.fixture(scope="module")
def encoder(cache):
    return load_encoder("demo")


@pytest.fixture(scope="module")
def sphere():
    return mesh_from_arrays(*procedural.icosphere(3), frame="sphere")


def test_smoke_shape_and_order(encoder, sphere):
    result = search_anchor(sphere, "a red sphere", encoder, AnchorConfig(n_views=8))
    assert len(result.candidates) == 8
    assert [c.neighbourhood for c in result.candidates] == sorted((c.neighbourhood for c in result.candidates), reverse=True)
    chosen = (result.azimuth, result.elevation, result.score)
    assert chosen in [tuple(c)[:3] for c in result.candidates]
    if not result.flat:
        assert chosen == tuple(result.candidates[0])[:3]
    scores = [c.score for c in result.candidates]
    assert all(-1 <= s <= 1 for s in scores)
    assert all(-60 <= c.elevation <= 60 and 0 <= c.azimuth < 360 for c in result.candidates)


@pytest.mark.acceptance  # measured: spread 0.0093 against FLAT_SPREAD 0.01
def test_flat_scores_are_flagged_and_prefer_a_view_at_or_above_the_horizon(encoder, sphere):
    # a plain gray sphere looks the same from everywhere: nothing to choose by
    result = search_anchor(sphere, "a red sphere", encoder, AnchorConfig())
    neighbourhood = [c.neighbourhood for c in result.candidates]
    assert result.spread == pytest.approx(max(neighbourhood) - min(neighbourhood))
    assert result.flat and result.spread < FLAT_SPREAD
    above = [c for c in result.candidates if c.elevation >= 0]
    assert (result.azimuth, result.elevation) == (above[0].azimuth, above[0].elevation)
    assert result.candidates[0].elevation < 0  # the unflagged rule would have looked from below
    assert "--anchor AZIM ELEV" in flat_warning(result) and result.to_json(1)["flat"] is True


@pytest.mark.acceptance  # measured: spread 0.147, 15 times FLAT_SPREAD
def test_a_view_that_shows_the_prompt_is_not_flat(encoder):
    mesh, colors = striped_on_one_side(direction(80.0, 30.0), subdivisions=3)
    result = search_anchor(mesh, "a blue and yellow striped sphere", encoder, AnchorConfig(n_views=24), colors=colors)
    assert not result.flat and result.spread > FLAT_SPREAD
    assert (result.azimuth, result.elevation) == tuple(result.candidates[0])[:2]


def test_ranking_by_gaussian_neighbourhood(encoder):
    side = direction(80.0, 30.0)
    mesh, colors = striped_on_one_side(side, subdivisions=3)
    prompt = "a blue and yellow striped sphere"
    result = search_anchor(mesh, prompt, encoder, AnchorConfig(n_views=24, smoothing=30.0), colors=colors)
    views = np.array([direction(c.azimuth, c.elevation) for c in result.candidates])
    scores = np.array([c.score for c in result.candidates])
    for view, candidate in zip(views, result.candidates):
        angles = np.array([angle_between(view, other) for other in views])
        weights = np.exp(-0.5 * (angles / 30.0) ** 2)
        assert candidate.neighbourhood == pytest.approx(float(weights @ scores / weights.sum()), abs=1e-6)
    neighbourhood = [c.neighbourhood for c in result.candidates]
    assert neighbourhood == sorted(neighbourhood, reverse=True)
    single = search_anchor(mesh, prompt, encoder, AnchorConfig(n_views=24, smoothing=0.0), colors=colors)
    assert [c.score for c in single.candidates] == sorted((c.score for c in single.candidates), reverse=True)
    assert all(c.score == c.neighbourhood for c in single.candidates)
    assert sorted(c.score for c in single.candidates) == pytest.approx(sorted(scores), abs=1e-6)


def test_scores_are_the_torch_encoder_s_cosines(encoder):
    """ONNX scores of the Open3D renders == cosine of the torch encoder's embeddings of them."""
    side = direction(120.0, 10.0)
    mesh, colors = striped_on_one_side(side, subdivisions=3)
    result = search_anchor(mesh, "a blue and yellow striped sphere", encoder, AnchorConfig(n_views=6), colors=colors)
    azimuth = np.array([c.azimuth for c in result.candidates])
    elevation = np.array([c.elevation for c in result.candidates])
    renders = raycast_render(mesh.vertices, mesh.faces, candidate_cameras(azimuth, elevation), encoder.image_size,
                             colors=colors)
    with torch.no_grad():
        image = torch.nn.functional.normalize(encoder.encode_image(renders.image.permute(0, 3, 1, 2)), dim=-1)
        text = torch.nn.functional.normalize(encoder.encode_text(["a blue and yellow striped sphere"]), dim=-1)
    expected = (image @ text.T)[:, 0].numpy()
    np.testing.assert_allclose([c.score for c in result.candidates], expected, atol=1e-4)


def test_batching_does_not_change_the_result(encoder):
    mesh, colors = striped_on_one_side(direction(300.0, -10.0), subdivisions=3)
    prompt = "a blue and yellow striped sphere"
    one = search_anchor(mesh, prompt, encoder, AnchorConfig(n_views=12, views_per_batch=1), colors=colors)
    all_ = search_anchor(mesh, prompt, encoder, AnchorConfig(n_views=12, views_per_batch=12), colors=colors)
    assert [c[:2] for c in one.candidates] == [c[:2] for c in all_.candidates]
    np.testing.assert_allclose([c.neighbourhood for c in one.candidates], [c.neighbourhood for c in all_.candidates],
                               atol=1e-5)
    np.testing.assert_allclose([c.score for c in one.candidates], [c.score for c in all_.candidates], atol=1e-5)


@pytest.mark.acceptance  # measured: 9.6 and 29.6 degrees off the pattern's side, against 45
@pytest.mark.parametrize("azimuth, elevation", [(200.0, 15.0), (40.0, -20.0)])
def test_anchor_faces_the_colour_pattern_repeatably(encoder, azimuth, elevation):
    side = direction(azimuth, elevation)
    mesh, colors = striped_on_one_side(side)
    prompt = "a blue and yellow striped sphere"
    first = search_anchor(mesh, prompt, encoder, AnchorConfig(), colors=colors)
    second = search_anchor(mesh, prompt, encoder, AnchorConfig(), colors=colors)
    assert angle_between(direction(first.azimuth, first.elevation), side) < 45.0
    assert first == second


@pytest.mark.acceptance  # measured: 25.4 and 23.1 degrees off the bumpy side, against 45
@pytest.mark.parametrize("azimuth, elevation", [(250.0, 20.0), (300.0, -30.0)])
def test_anchor_faces_the_bumpy_side(encoder, azimuth, elevation):
    side = direction(azimuth, elevation)
    result = search_anchor(bumpy_on_one_side(side), "a bumpy sphere", encoder, AnchorConfig())
    assert angle_between(direction(result.azimuth, result.elevation), side) < 45.0


@pytest.mark.acceptance  # measured: 16.1 degrees off, against 45
def test_quantized_scoring_finds_the_pattern_too(encoder):
    side = direction(200.0, 15.0)
    mesh, colors = striped_on_one_side(side)
    config = AnchorConfig(n_views=32, quantized=True)
    result = search_anchor(mesh, "a blue and yellow striped sphere", encoder, config, colors=colors)
    assert angle_between(direction(result.azimuth, result.elevation), side) < 45.0


def test_invisible_mesh_raises_before_exporting(tmp_path, monkeypatch, encoder, sphere):
    monkeypatch.setenv("TEXT2MESH_CACHE", str(tmp_path))
    # a flat square in the horizontal plane is seen edge-on from every camera at elevation 0
    square = mesh_from_arrays(np.float32([[0, 0, 0], [1, 0, 0], [0, 0, 1], [1, 0, 1]]), np.int64([[0, 2, 1], [1, 2, 3]]))
    with pytest.raises(MeshError, match="no candidate view sees the mesh"):
        search_anchor(square, "a red sphere", encoder, AnchorConfig(n_views=8, elevation_band=(0.0, 0.0)))
    collapsed = dataclasses.replace(sphere, vertices=np.zeros_like(sphere.vertices))
    with pytest.raises(MeshError, match="no candidate view sees the mesh"):
        search_anchor(collapsed, "a red sphere", encoder, AnchorConfig(n_views=8))
    assert not list(tmp_path.iterdir())  # nothing was exported for a search that cannot succeed


def test_bad_arguments_raise(encoder, sphere):
    with pytest.raises(ConfigError, match="prompt"):
        search_anchor(sphere, "  ", encoder, AnchorConfig(n_views=4))
    with pytest.raises(MeshError, match=r"colors must have shape \[642, 3\]"):
        search_anchor(sphere, "a red sphere", encoder, AnchorConfig(n_views=4), colors=np.zeros((3, 3)))
    with pytest.raises(MeshError, match="colors must lie in"):
        search_anchor(sphere, "a red sphere", encoder, AnchorConfig(n_views=4),
                      colors=np.full((len(sphere.vertices), 3), 2.0))
    no_faces = dataclasses.replace(sphere, faces=np.zeros((0, 3), np.int64))
    with pytest.raises(MeshError, match="no faces"):
        search_anchor(no_faces, "a red sphere", encoder, AnchorConfig(n_views=4))

