"""The demo encoder's training data: styles, captions, vertex fields and renders."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from text2mesh.io import vertex_normals
from tools.demo_encoder.data import (
    COLOURS,
    MULTICOLOURED,
    OBJECTS,
    PATTERNS,
    Style,
    _separated_points,
    caption,
    sample_style,
    training_mesh,
    twin_style,
    vertex_fields,
)
from tools.demo_encoder.dataset import RenderSet, augment_batch, make_render_set


def test_styles_cover_the_vocabulary():
    rng = np.random.default_rng(0)
    styles = [sample_style(rng) for _ in range(600)]
    assert {s.object for s in styles} == set(OBJECTS)
    assert {s.pattern for s in styles} == set(PATTERNS) | {MULTICOLOURED}
    assert {c for s in styles for c in s.colours} == set(COLOURS)
    for s in styles:
        expected = 0 if s.uncoloured or s.pattern == MULTICOLOURED else 1 if s.pattern == "plain" else 2
        assert len(s.colours) == expected
        assert len(set(s.colours)) == len(s.colours)


def test_twins_differ_in_geometry_or_pattern_only():
    rng = np.random.default_rng(2)
    kinds = set()
    for _ in range(300):
        style = sample_style(rng)
        twin = twin_style(style, rng)
        assert twin.object == style.object and twin.seed != style.seed
        assert twin.colours[:1] == style.colours[:1]
        flipped = twin.bumpy != style.bumpy
        repatterned = twin.pattern != style.pattern
        assert flipped != repatterned
        assert len(twin.colours) == (0 if not style.colours else 1 if twin.pattern == "plain" else 2)
        kinds.add("geometry" if flipped else "pattern")
    assert kinds == {"geometry", "pattern"}


def test_captions_never_say_anything_wrong():
    rng = np.random.default_rng(1)
    for _ in range(300):
        style = sample_style(rng)
        text = caption(style, rng)
        words = set(text.replace(",", " ").split())
        named = {c for c in COLOURS if c in words} | ({"gray"} if "grey" in words else set())
        assert named <= set(style.colours) | ({"gray"} if style.uncoloured else set()), (style, text)
        assert ("bumpy" in words) == style.bumpy
        assert not ("smooth" in words and style.bumpy)
        assert {o for o in OBJECTS if o in words} <= {style.object}
        wrong_patterns = {"striped", "checkered", "spotted", "stripes", "checks", "spots"} & words
        if style.pattern in ("plain", MULTICOLOURED):
            assert not wrong_patterns
            assert (style.pattern == MULTICOLOURED) == bool({"multicoloured", "multicolored", "colourful"} & words)
        else:
            assert wrong_patterns, text


def test_vertex_fields_shapes_ranges_and_determinism():
    vertices, faces = training_mesh("sphere")
    normals = vertex_normals(vertices, faces)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1, atol=1e-5)
    assert (np.sum(normals * vertices, axis=1) > 0).all()  # outward on a sphere
    style = Style("sphere", "striped", ("blue", "yellow"), True, seed=5)
    fields = vertex_fields(style, vertices, normals)
    colours, displacement = fields.colours, fields.displacement
    np.testing.assert_array_equal(colours, vertex_fields(style, vertices, normals).colours)
    assert colours.shape == vertices.shape and colours.dtype == np.float32
    assert colours.min() >= 0 and colours.max() <= 1
    assert np.abs(displacement).max() <= 0.1 and np.abs(displacement).max() > 0.01
    contrast, blue = _blue_yellow_split(colours)
    assert contrast > 0.15 and 0.25 < blue.mean() < 0.75  # two bands of about equal area
    smooth = vertex_fields(Style("sphere", "plain", (), False, seed=5), vertices, normals)
    assert smooth.colours is None and np.abs(smooth.displacement).max() < 0.01 and not smooth.faint


def _blue_yellow_split(colours):
    """Contrast (5th to 95th percentile) of blue minus yellow, and the vertices on the blue side."""
    score = colours[:, 2] - colours[:, :2].mean(1)
    low, high = np.percentile(score, [5, 95])
    return high - low, score > (low + high) / 2


def test_some_patterns_are_faint_most_are_not():
    """A share of two-colour styles are faint (a field whose pattern is still forming), of two kinds:
    washed towards gray, or a nearly uniform blend that may sit close to one of the two colours."""
    vertices, faces = training_mesh("sphere")
    normals = vertex_normals(vertices, faces)
    fields = [vertex_fields(Style("sphere", "striped", ("blue", "yellow"), False, seed), vertices, normals).colours
              for seed in range(60)]
    contrasts = np.array([_blue_yellow_split(colours)[0] for colours in fields])
    faint = contrasts < 0.6
    assert 0.2 < faint.mean() < 0.55
    assert (contrasts > 0.9).mean() > 0.4
    mean_colours = np.array([colours.mean(0) for colours in fields])
    spread = mean_colours.max(1) - mean_colours.min(1)
    assert (faint & (spread > 0.45)).any()  # a faint pattern on a strongly blue or yellow ground
    assert (faint & (spread < 0.2)).any()  # and one on a grayish ground


def test_a_style_that_may_not_be_faint_is_drawn_at_full_contrast():
    """The held-out pattern task's styles: the same fields as in training, minus the faint curriculum."""
    vertices, faces = training_mesh("sphere")
    normals = vertex_normals(vertices, faces)
    faint_seen = 0
    for seed in range(40):
        style = Style("sphere", "striped", ("blue", "yellow"), False, seed)
        allowed = vertex_fields(style, vertices, normals).colours
        clear = vertex_fields(replace(style, may_be_faint=False), vertices, normals).colours
        assert _blue_yellow_split(clear)[0] > 0.6
        if not np.array_equal(clear, allowed):  # only a faint draw differs, and it has less contrast
            assert _blue_yellow_split(allowed)[0] < 0.8 * _blue_yellow_split(clear)[0]
            faint_seen += 1
    assert 5 <= faint_seen <= 25


def test_the_faint_flag_tells_the_faint_draws_of_the_training_fields():
    """Oracle: a faint draw is exactly one whose field differs from the full-contrast draw."""
    vertices, faces = training_mesh("torus")
    normals = vertex_normals(vertices, faces)
    answers = []
    for seed in range(30):
        style = Style("torus", PATTERNS[1 + seed % 3], ("red", "white"), bool(seed % 2), seed)
        fields = vertex_fields(style, vertices, normals)
        clear = vertex_fields(replace(style, may_be_faint=False), vertices, normals)
        differs = not np.array_equal(fields.colours, clear.colours)
        assert fields.faint == differs and not clear.faint
        answers.append(differs)
    assert 0.15 < np.mean(answers) < 0.7
    for style in (Style("cube", "plain", ("red",), False, 1), Style("cube", "plain", (), True, 2),
                  Style("cube", MULTICOLOURED, (), False, 3)):
        assert not vertex_fields(style, vertices, normals).faint


def test_spots_are_separate_dots_covering_a_minority():
    vertices, faces = training_mesh("vase")
    normals = vertex_normals(vertices, faces)
    for seed in range(5):
        colours = vertex_fields(Style("vase", "spotted", ("blue", "yellow"), False, seed), vertices, normals).colours
        _, blue = _blue_yellow_split(colours)
        assert 0.1 < (~blue).mean() < 0.4  # yellow dots on a blue ground
    rng = np.random.default_rng(0)
    points = _separated_points(vertices.astype(np.float64), 30, 0.2, rng)
    assert 3 <= len(points) <= 30
    distances = np.linalg.norm(points[:, None] - points[None], axis=-1) + np.eye(len(points))
    assert distances.min() >= 0.2


def test_vertex_fields_reject_mismatched_normals():
    vertices, faces = training_mesh("cube")
    with pytest.raises(ValueError, match="normals"):
        vertex_fields(Style("cube", "plain", ("red",), False, 0), vertices, vertices[:10])


def test_render_set_is_seeded_and_looks_like_the_mesh():
    first = make_render_set(4, 2, 32, seed=3)
    second = make_render_set(4, 2, 32, seed=3)
    np.testing.assert_array_equal(first.images, second.images)
    assert first.images.shape == (8, 32, 32, 3) and first.images.dtype == np.uint8
    assert first.masks.any(axis=(1, 2)).all()
    np.testing.assert_array_equal(first.style_index, [0, 0, 1, 1, 2, 2, 3, 3])
    assert len(first.captions) == 4 and all(len(c) == len(first.captions[0]) for c in first.captions)


def test_render_set_records_which_styles_were_drawn_faint_and_caches_it(tmp_path):
    data = make_render_set(40, 1, 16, seed=2)
    expected = []
    for style in data.styles:
        vertices, faces = training_mesh(style.object)
        expected.append(vertex_fields(style, vertices, vertex_normals(vertices, faces)).faint)
    assert data.faint.dtype == bool and data.faint.tolist() == expected and 0 < sum(expected) < 40
    data.save(tmp_path / "set.npz")
    loaded = RenderSet.load(tmp_path / "set.npz")
    np.testing.assert_array_equal(loaded.faint, data.faint)
    np.testing.assert_array_equal(loaded.images, data.images)
    assert loaded.styles == data.styles and loaded.captions == data.captions


def test_augment_batch_keeps_shape_range_and_crops_on_the_mesh():
    data = make_render_set(6, 1, 64, seed=4)
    images = torch.from_numpy(data.images).permute(0, 3, 1, 2).float() / 255
    generator = torch.Generator().manual_seed(0)
    out = augment_batch(images, torch.from_numpy(data.masks), generator, plain=0.0, local=1.0)
    assert out.shape == images.shape and out.min() >= 0 and out.max() <= 1
    # every crop shows mesh: never a nearly uniform patch of background
    assert (out.flatten(1).std(1) > 0.02).all()
