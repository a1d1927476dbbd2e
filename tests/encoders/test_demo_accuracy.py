"""Held-out zero-shot accuracy of the shipped demo encoder on fresh renders (new seeds and views)."""

from __future__ import annotations

import pytest
import torch

from text2mesh.encoders.demo import load_demo_model
from text2mesh.encoders.demo.evaluate import make_zero_shot_set, zero_shot_accuracy

# Neither the training data (seed 0), the validation set nor the held-out set of the model card.
FRESH_SEED = 20_261_212


@pytest.mark.slow
def test_zero_shot_accuracy_on_fresh_renders():
    model, info = load_demo_model()
    data = make_zero_shot_set(per_task=110, image_size=info["image_size"], seed=FRESH_SEED)
    assert len(data.images) == 330
    accuracy = zero_shot_accuracy(model, info, data)
    print(accuracy)
    assert accuracy.colour >= 0.90
    assert accuracy.pattern >= 0.80
    assert accuracy.geometry >= 0.85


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
