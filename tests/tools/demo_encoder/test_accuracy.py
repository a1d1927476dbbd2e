"""Held-out zero-shot accuracy of the shipped demo encoder on fresh renders (new seeds and views)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from text2mesh.encoders.demo import load_demo_model
from tools.demo_encoder.evaluate import make_zero_shot_set, zero_shot_accuracy

# Neither the training data (seed 0), the validation set nor the held-out set of the model card.
FRESH_SEED = 20_261_212


@pytest.fixture(scope="module")
def fresh_accuracy():
    model, info = load_demo_model()
    data = make_zero_shot_set(per_task=110, image_size=info["image_size"], seed=FRESH_SEED)
    assert len(data.images) == 330
    return zero_shot_accuracy(model, info, data)


# measured on these fresh renders: colour 0.909, geometry 0.918, pattern 0.891
@pytest.mark.slow
@pytest.mark.acceptance  # margin 0.009
def test_colour_accuracy_on_fresh_renders(fresh_accuracy):
    assert fresh_accuracy.colour >= 0.90


@pytest.mark.slow
@pytest.mark.acceptance  # margin 0.068
def test_geometry_accuracy_target(fresh_accuracy):
    assert fresh_accuracy.geometry >= 0.85


@pytest.mark.slow
@pytest.mark.acceptance  # margin 0.091
def test_pattern_accuracy_target(fresh_accuracy):
    assert fresh_accuracy.pattern >= 0.80


@pytest.mark.slow
def test_pattern_confusion_counts_every_pattern_image_once(fresh_accuracy):
    confusion = np.array(fresh_accuracy.pattern_confusion)
    assert confusion.shape == (4, 4) and confusion.sum() == 110
    assert confusion.sum(1).tolist() == [28, 28, 27, 27]  # patterns in turn
    assert np.trace(confusion) / confusion.sum() == pytest.approx(fresh_accuracy.pattern)


@pytest.mark.slow
def test_chance_level_for_an_untrained_model():
    """The measure itself can fail: a randomly initialised model of the same config is near chance."""
    import json

    from text2mesh.encoders.demo import CONFIG_FILE, DEMO_DIRECTORY, build_model

    config = json.loads((DEMO_DIRECTORY / CONFIG_FILE).read_text())
    torch.manual_seed(0)
    model = build_model(config["model_cfg"]).eval()
    _, info = load_demo_model()
    accuracy = zero_shot_accuracy(model, info, make_zero_shot_set(per_task=12, image_size=64, seed=FRESH_SEED + 1))
    assert accuracy.colour < 0.5 and accuracy.pattern < 0.6
