"""The demo encoder's model card, written by the training script from config.json."""

from __future__ import annotations

import copy
import json

from text2mesh.encoders.demo import CONFIG_FILE, DEMO_DIRECTORY
from tools.demo_encoder.card import write_model_card


def _shipped_config() -> dict:
    return json.loads((DEMO_DIRECTORY / CONFIG_FILE).read_text())


def test_shipped_card_is_what_the_shipped_config_writes(tmp_path):
    """The card next to the weights says what config.json says (no hand edits that drift)."""
    write_model_card(tmp_path / "MODEL_CARD.md", _shipped_config())
    assert (tmp_path / "MODEL_CARD.md").read_text() == (DEMO_DIRECTORY / "MODEL_CARD.md").read_text()


def test_card_names_the_image_tower_of_the_config(tmp_path):
    config = _shipped_config()
    vit, resnet = copy.deepcopy(config), copy.deepcopy(config)
    vit["model_cfg"]["vision_cfg"] = {"image_size": 64, "layers": 4, "width": 128, "patch_size": 8, "head_width": 32}
    resnet["model_cfg"]["vision_cfg"] = {"image_size": 64, "layers": [1, 2, 1, 1], "width": 24, "head_width": 32}
    write_model_card(tmp_path / "vit.md", vit)
    write_model_card(tmp_path / "resnet.md", resnet)
    vit_text, resnet_text = (tmp_path / "vit.md").read_text(), (tmp_path / "resnet.md").read_text()
    assert "- Vision: ViT, 64x64 input, patch 8" in vit_text and "ModifiedResNet" not in vit_text
    assert "ModifiedResNet" in resnet_text and "blocks per stage (1, 2, 1, 1)" in resnet_text
    assert "ViT" not in resnet_text and "width 24" in resnet_text
    assert not list(tmp_path.glob("*.partial"))


def test_card_tabulates_the_pattern_confusion_and_names_the_commonest_mistake(tmp_path):
    config = _shipped_config()
    config["held_out_pattern_confusion"] = [[9, 1, 0, 0], [0, 8, 0, 2], [0, 0, 4, 6], [0, 1, 0, 9]]
    write_model_card(tmp_path / "card.md", config)
    text = (tmp_path / "card.md").read_text()
    assert "| shown \\ chosen | plain | striped | checkered | spotted |" in text
    assert "| checkered | 0 | 0 | 4 | 6 |" in text
    assert "The most common mistake: checkered taken for spotted, 6 times in 10." in text
    del config["held_out_pattern_confusion"]  # a config written before confusions were recorded
    write_model_card(tmp_path / "old.md", config)
    assert "shown \\ chosen" not in (tmp_path / "old.md").read_text()


def test_card_describes_the_auxiliary_pattern_head_only_when_it_was_used(tmp_path):
    config = _shipped_config()
    config["training"].update(pattern_head=0.5, pattern_head_fade=0.33)
    write_model_card(tmp_path / "head.md", config)
    assert "An auxiliary loss, weighted 0.5, trains a linear head" in (tmp_path / "head.md").read_text()
    assert "Its weight falls linearly towards zero over the last 33% of the schedule." in (tmp_path / "head.md").read_text()
    del config["training"]["pattern_head_fade"]  # a config written before the fade existed
    write_model_card(tmp_path / "constant.md", config)
    assert "trains a linear head" in (tmp_path / "constant.md").read_text()
    assert "falls linearly" not in (tmp_path / "constant.md").read_text()
    config["training"]["pattern_head"] = 0.0  # without the head
    write_model_card(tmp_path / "off.md", config)
    assert "auxiliary" not in (tmp_path / "off.md").read_text()
    del config["training"]["pattern_head"]  # a config written before the head existed
    write_model_card(tmp_path / "old.md", config)
    assert "auxiliary" not in (tmp_path / "old.md").read_text()


def test_the_cards_retraining_command_gives_the_recorded_recipe():
    """The second command of the shipped card, parsed by the training script, is its config's recipe."""
    import shlex

    from tools.demo_encoder.train import _parser

    text = (DEMO_DIRECTORY / "MODEL_CARD.md").read_text()
    section = text.split("## Retraining", 1)[1].replace("\\\n", " ")
    commands = [line.split() for line in section.splitlines() if "python -m tools.demo_encoder.train" in line]
    assert len(commands) == 2
    words = shlex.split(" ".join(commands[1]))
    args = _parser().parse_args(words[words.index("--output"):])
    recorded = _shipped_config()["training"]
    for name in ("seed", "steps", "pattern_head", "threads", "precision"):
        assert getattr(args, name) == recorded[name], name
    assert args.stop_after == recorded["stopped_after"]
    # the defaults are the shipped recipe too (the first command writes the files next to the card)
    defaults = _parser().parse_args([])
    assert (defaults.seed, defaults.steps, defaults.stop_after, defaults.pattern_head) == (
        recorded["seed"], recorded["steps"], recorded["stopped_after"], recorded["pattern_head"])
