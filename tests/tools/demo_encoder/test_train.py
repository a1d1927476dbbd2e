"""The demo encoder's training script: a tiny whole run, its inputs and its loss."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from text2mesh.encoders.demo import CONFIG_FILE, WEIGHTS_FILE, build_model, load_demo_model
from tools.demo_encoder.card import write_model_card
from tools.demo_encoder.data import MULTICOLOURED, Style
from tools.demo_encoder.dataset import RenderSet, render_styles
from tools.demo_encoder.train import (
    MODEL_CFG,
    PATTERN_HEAD_FADE,
    _contrastive_loss,
    _encode,
    _pattern_head_loss,
    _pattern_head_weight,
    _pattern_labels,
    _TrunkFeatures,
    main,
)

TINY = ["--styles", "6", "--views", "1", "--steps", "2", "--batch", "6", "--validation", "2", "--held-out", "2",
        "--eval-every", "1"]


@pytest.mark.slow
def test_a_two_step_run_writes_loadable_files_and_repeats_itself(tmp_path, capsys):
    cache = tmp_path / "cache"
    assert main([*TINY, "--output", str(tmp_path / "a"), "--cache", str(cache)]) == 0
    first = capsys.readouterr().out
    assert "rendering 6 training images" in first and "validation at step 1" in first
    assert "held-out zero-shot accuracy" in first
    assert main([*TINY, "--output", str(tmp_path / "b"), "--cache", str(cache)]) == 0
    assert "using cached renders" in capsys.readouterr().out

    config = json.loads((tmp_path / "a" / CONFIG_FILE).read_text())
    assert config["training"]["steps"] == 2 and config["training"]["styles"] == 6
    assert config["training"]["precision"] == "bfloat16" and config["training"]["renders_from_cache"] is False
    assert json.loads((tmp_path / "b" / CONFIG_FILE).read_text())["training"]["renders_from_cache"] is True
    assert set(config["held_out_accuracy"]) == {"colour", "pattern", "geometry", "geometry_gray", "images"}
    assert len(config["held_out_pattern_confusion"]) == 4 and all(len(row) == 4 for row in config["held_out_pattern_confusion"])
    write_model_card(tmp_path / "card.md", config)
    assert (tmp_path / "card.md").read_text() == (tmp_path / "a" / "MODEL_CARD.md").read_text()
    _, info = load_demo_model(directory=tmp_path / "a")  # checksum verified on load
    assert info["sha256"] == config["weights"]["sha256"]
    # seeded: the same arguments give the same weights, from fresh renders or the cache
    assert (tmp_path / "a" / WEIGHTS_FILE).read_bytes() == (tmp_path / "b" / WEIGHTS_FILE).read_bytes()
    assert not list(tmp_path.rglob("*.partial*"))

    # the auxiliary pattern head (on by default) shapes the weights but is not shipped with them
    assert config["training"]["pattern_head"] == 0.5
    assert "auxiliary loss, weighted 0.5" in (tmp_path / "a" / "MODEL_CARD.md").read_text()
    assert main([*TINY, "--pattern-head", "0", "--output", str(tmp_path / "c"), "--cache", str(cache)]) == 0
    assert json.loads((tmp_path / "c" / CONFIG_FILE).read_text())["training"]["pattern_head"] == 0
    assert "auxiliary" not in (tmp_path / "c" / "MODEL_CARD.md").read_text()
    assert (tmp_path / "c" / WEIGHTS_FILE).read_bytes() != (tmp_path / "a" / WEIGHTS_FILE).read_bytes()
    load_demo_model(directory=tmp_path / "a")  # strict: the head's parameters are not in the file


@pytest.mark.parametrize("flag", ["--steps", "--batch", "--stop-after", "--validation", "--held-out"])
def test_non_positive_counts_are_one_line_errors(flag, tmp_path, capsys):
    assert main([flag, "0", "--output", str(tmp_path / "out"), "--cache", str(tmp_path / "cache")]) == 1
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and flag in error and "positive" in error
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()


@pytest.mark.parametrize("weight", ["-0.5", "nan", "inf"])
def test_a_bad_pattern_head_weight_is_a_one_line_error(weight, tmp_path, capsys):
    assert main(["--pattern-head", weight, "--output", str(tmp_path / "out"), "--cache", str(tmp_path / "cache")]) == 1
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "--pattern-head" in error
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()


def test_pattern_labels_name_the_pattern_of_coloured_full_contrast_styles_only():
    styles = [Style("sphere", "plain", ("red",), False, 0),
              Style("cube", "spotted", ("red", "blue"), True, 1, may_be_faint=False),
              Style("vase", "plain", (), True, 2), Style("torus", MULTICOLOURED, (), False, 3),
              Style("torus", "checkered", ("black", "white"), False, 4, may_be_faint=False)]
    labels = _pattern_labels(_render_set_of(styles))
    assert labels.dtype == torch.int64 and labels.tolist() == [0, 3, -1, -1, 2]
    patterned = [Style("sphere", "striped", ("blue", "yellow"), False, seed) for seed in range(20)]
    data = _render_set_of(patterned)
    assert data.faint.any() and not data.faint.all()
    assert _pattern_labels(data).tolist() == [-1 if faint else 1 for faint in data.faint]


def _render_set_of(styles):
    images, masks, faint = render_styles(styles, 1, 16, np.random.default_rng(0))
    return RenderSet(images, masks, np.arange(len(styles)), styles, [["a"]] * len(styles), faint)


def test_pattern_head_loss_is_the_cross_entropy_of_the_labelled_renders():
    generator = torch.Generator().manual_seed(0)
    head = torch.nn.Linear(8, 4, bias=False)
    features = F.normalize(torch.randn(5, 8, generator=generator), dim=1).requires_grad_()
    labels = torch.tensor([2, -1, 0, 3, -1])
    loss = _pattern_head_loss(head, features, labels)
    log_probabilities = F.log_softmax(10 * features @ head.weight.T, dim=1)
    expected = -(log_probabilities[0, 2] + log_probabilities[2, 0] + log_probabilities[3, 3]) / 3
    torch.testing.assert_close(loss, expected)
    loss.backward()
    assert features.grad[[1, 4]].abs().max() == 0 and features.grad[[0, 2, 3]].abs().min() > 0
    # a batch without a pattern to name adds nothing, rather than a nan
    none = _pattern_head_loss(head, features, torch.full((5,), -1))
    assert none.item() == 0.0


def test_trunk_features_are_the_unit_mean_of_the_last_stage_and_leave_the_model_as_built():
    torch.manual_seed(0)
    model = build_model(MODEL_CFG).eval()
    images = torch.randn(3, 3, MODEL_CFG["vision_cfg"]["image_size"], MODEL_CFG["vision_cfg"]["image_size"])
    trunk = _TrunkFeatures(model)
    embedding = model.encode_image(images)
    visual = model.visual  # the ModifiedResNet's stages, run by hand as the oracle
    stages = visual.layer4(visual.layer3(visual.layer2(visual.layer1(visual.stem(images)))))
    expected = F.normalize(stages.mean((2, 3)), dim=-1)
    assert trunk.channels == stages.shape[1] == 768
    torch.testing.assert_close(trunk.pooled(), expected)
    torch.testing.assert_close(trunk.pooled().norm(dim=-1), torch.ones(3))
    # the head's loss reaches the trunk but not the attention pool after it
    labels = torch.tensor([0, 2, -1])
    _pattern_head_loss(torch.nn.Linear(trunk.channels, 4, bias=False), trunk.pooled(), labels).backward()
    # (bn3, not conv3: open_clip starts each block's last batch-norm scale at zero)
    assert visual.layer4[0].bn3.weight.grad.abs().max() > 0 and visual.attnpool.c_proj.weight.grad is None
    trunk.remove()
    assert not visual.layer4._forward_hooks
    torch.testing.assert_close(model.encode_image(images), embedding)


def test_pattern_head_weight_is_full_then_falls_linearly_to_zero_over_the_fade():
    total = 300
    weights = [_pattern_head_weight(0.5, step, total) for step in range(total)]
    fade_start = total - round(PATTERN_HEAD_FADE * total)
    assert weights[:fade_start + 1] == [0.5] * (fade_start + 1)
    steps = np.diff(weights[fade_start:])
    np.testing.assert_allclose(steps, -0.5 / (PATTERN_HEAD_FADE * total), rtol=1e-9)
    assert 0 < weights[-1] < 0.5 / (PATTERN_HEAD_FADE * total) + 1e-12
    assert _pattern_head_weight(0.0, 10, total) == 0.0


def _reference_loss(image, text, scale, same):
    """The symmetric soft-target InfoNCE, one row at a time."""
    rows, columns = [], []
    for i in range(len(image)):
        logits = scale * image[i] @ text.T
        rows.append(-(same[i].float() / same[i].sum() * F.log_softmax(logits, 0)).sum())
        logits = scale * text[i] @ image.T
        columns.append(-(same[:, i].float() / same[:, i].sum() * F.log_softmax(logits, 0)).sum())
    return (torch.stack(rows).mean() + torch.stack(columns).mean()) / 2


def test_contrastive_loss_matches_a_row_by_row_reference():
    generator = torch.Generator().manual_seed(0)
    image = F.normalize(torch.randn(6, 8, generator=generator, dtype=torch.float64), dim=1)
    text = F.normalize(torch.randn(6, 8, generator=generator, dtype=torch.float64), dim=1)
    same = torch.eye(6, dtype=torch.bool)
    same[0, 1] = same[1, 0] = True  # two images of one style share their captions
    logit_scale = torch.tensor(2.0, dtype=torch.float64)
    loss = _contrastive_loss(image, text, logit_scale, same)
    torch.testing.assert_close(loss, _reference_loss(image, text, logit_scale.exp(), same))


def test_bfloat16_steps_follow_the_float32_ones():
    """The autocast forward and its gradients stay close to float32's (its oracle)."""
    import open_clip

    torch.manual_seed(0)
    model = build_model(MODEL_CFG).to(memory_format=torch.channels_last).train()
    images = torch.randn(8, 3, 64, 64)
    tokens = open_clip.tokenize(["a blue and yellow striped vase", "a bumpy red sphere"] * 4, context_length=32)
    results = {}
    for precision in ("float32", "bfloat16"):
        model.zero_grad()
        image, text = _encode(model, images, tokens, precision)
        assert image.dtype == text.dtype == torch.float32 and image.shape == text.shape == (8, 128)
        (image @ text.T).logsumexp(1).mean().backward()
        grads = torch.cat([p.grad.flatten() for p in model.parameters() if p.grad is not None])
        results[precision] = image, text, grads
    (image32, text32, grads32), (image16, text16, grads16) = results["float32"], results["bfloat16"]
    assert (image16 * image32).sum(1).min() > 0.999 and (text16 * text32).sum(1).min() > 0.999
    assert F.cosine_similarity(grads16, grads32, dim=0) > 0.99
    torch.testing.assert_close(image16.norm(dim=1), torch.ones(8))
