"""The reference demos as presets: every resolved setting against the demo scripts' table."""

import dataclasses
import math

import pytest

from text2mesh.configs import leaf_values
from text2mesh.errors import ConfigError
from text2mesh.pipeline.config import StylizeConfig, validate_config
from text2mesh.pipeline.presets import PRESETS, apply_preset, describe_presets

# The table of the demo scripts (threedle/text2mesh demo/run_*.sh), written out: anchor in the
# scripts' radians (azimuth, elevation), background, seed, and what differs from the common recipe.
TABLE = {
    "alien_cobble": ((1.96349, 0.6283), (1.0, 1.0, 1.0), 41, {}),
    "alien_wood": ((1.96349, 0.6283), (1.0, 1.0, 1.0), 44, {}),
    "candle": ((1.96349, 0.6283), (1.0, 1.0, 1.0), 102, {}),
    "vase": ((1.96349, 0.6283), (1.0, 1.0, 1.0), 131, {}),
    "lamp": ((1.96349, 0.6283), (0.0, 0.0, 0.0), 78942387, {}),
    "horse": ((5.4, 0.4), (0.0, 0.0, 0.0), 48240889, {}),
    "shoe": ((0.5, 0.6283), (1.0, 1.0, 1.0), 11, {}),
    "ninja": ((0.0, 0.0), (1.0, 1.0, 1.0), 29, {"sigma": 12.0, "crop_scale": 0.4, "standardize": True,
                                                  "progressive": False, "symmetry": "z"}),
}
COMMON = {"sigma": 5.0, "n_augs": 1, "local_augs": 4, "displ_augs": 4, "crop_scale": 0.1, "displ_crop_scale": 0.1,
          "branch_depth": 2, "depth": 4, "width": 256, "lr": 5e-4, "lr_decay": 0.9, "lr_step": 100, "iterations": 1500,
          "view_sigma": (45.0, 90.0), "n_views": 5, "max_displacement": 0.1, "progressive": True,
          "standardize": False, "symmetry": None}


def _resolved(name, given=frozenset(), **changes):
    config = dataclasses.replace(StylizeConfig(mesh="m.obj", preset=name), **changes)
    return apply_preset(config, set(given))


@pytest.mark.parametrize("name", sorted(TABLE))
def test_every_preset_resolves_to_the_table(name):
    anchor, background, seed, other = TABLE[name]
    config = _resolved(name)
    validate_config(config)
    values = {key: value for key, (_, value) in leaf_values(config).items()}
    for key, expected in {**COMMON, **other}.items():
        assert values[key] == expected, key
    assert config.views.anchor == pytest.approx((math.degrees(anchor[0]), math.degrees(anchor[1])), abs=1e-3)
    assert config.views.background == background and config.optimizer.seed == seed
    assert config.prompt == PRESETS[name].prompt and config.preset == name


def test_flags_given_override_the_preset_and_a_prompt_wins():
    config = _resolved("horse", given={"seed", "background"}, prompt="a zebra",
                       optimizer=dataclasses.replace(StylizeConfig().optimizer, seed=7),
                       views=dataclasses.replace(StylizeConfig().views, background=(0.5, 0.5, 0.5)))
    assert config.optimizer.seed == 7 and config.views.background == (0.5, 0.5, 0.5) and config.prompt == "a zebra"
    assert config.views.anchor == pytest.approx((math.degrees(5.4), math.degrees(0.4)), abs=1e-3)


def test_no_preset_changes_nothing_and_an_unknown_one_is_refused():
    config = StylizeConfig(mesh="m.obj", prompt="a red vase")
    assert apply_preset(config, set()) == config
    with pytest.raises(ConfigError, match="--preset 'teapot' is not a preset; choose one of alien_cobble"):
        apply_preset(dataclasses.replace(config, preset="teapot"), set())


def test_the_ninja_anchor_faces_the_front_and_the_listing_shows_what_differs():
    listing = describe_presets()
    ninja = listing[listing.index("ninja:"):]
    assert "--sigma 12" in ninja and "--crop-scale 0.4" in ninja and "--symmetry z" in ninja
    assert "--seed 29" in ninja and "--anchor 0 0" in ninja
