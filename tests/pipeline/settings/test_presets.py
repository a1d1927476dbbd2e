"""The reference demos as presets: every resolved setting against the demo scripts' table."""

import dataclasses
import math
import shlex

import pytest

from text2mesh.cli_flags import leaf_values
from text2mesh.errors import ConfigError
from text2mesh.pipeline.settings.presets import PRESETS, apply_preset, describe_presets
from text2mesh.pipeline.settings.stylize import StylizeConfig, validate_config

# The reference's demo commands (threedle/text2mesh demo/run_all.sh), written out flag for flag but for
# the paths and the flags every line shares (--run branch --clamp tanh --normclamp tanh --clipavg view
# --frontview --save_render --maxcrop 1.0 --normal_learning_rate), and the defaults of its main.py.
DEMOS = {
    "horse": "--prompt an image of a horse in an astronaut suit --sigma 5.0 --geoloss --n_normaugs 4 --n_augs 1 "
             "--normmincrop 0.1 --normmaxcrop 0.1 --colordepth 2 --normdepth 2 --frontview_std 4 --lr_decay 0.9 "
             "--seed 48240889 --n_iter 1500 --frontview_center 5.4 0.4",
    "hulk": '--prompt "a 3D rendering of the Hulk in unreal engine" --sigma 12.0 --n_normaugs 4 --n_augs 1 '
            "--normmincrop 0.1 --normmaxcrop 0.4 --geoloss --colordepth 2 --normdepth 2 --frontview_std 4 "
            "--lr_decay 0.9 --seed 23 --n_iter 1500 --learning_rate 0.0005 --standardize --no_pe --symmetry "
            "--background 1 1 1",
    "lamp": "--prompt an image of a lamp made of brick --sigma 5.0 --geoloss --n_normaugs 4 --n_augs 1 --normmincrop 0.1 "
            "--normmaxcrop 0.1 --colordepth 2 --normdepth 2 --frontview_std 4 --lr_decay 0.9 --seed 78942387 "
            "--n_iter 1500 --learning_rate 0.0005 --frontview_center 1.96349 0.6283",
    "ninja": '--prompt "a 3D rendering of a ninja in unreal engine" --sigma 12.0 --n_normaugs 4 --n_augs 1 '
             "--normmincrop 0.1 --normmaxcrop 0.4 --geoloss --colordepth 2 --normdepth 2 --frontview_std 4 "
             "--lr_decay 0.9 --seed 29 --n_iter 1500 --learning_rate 0.0005 --standardize --no_pe --symmetry "
             "--background 1 1 1",
    "shoe": '--prompt "an image of a shoe made of cactus" --sigma 5.0 --n_normaugs 4 --n_augs 1 --normmincrop 0.1 '
            "--normmaxcrop 0.1 --geoloss --colordepth 2 --normdepth 2 --frontview_std 4 --lr_decay 0.9 --seed 11 "
            "--n_iter 1500 --learning_rate 0.0005 --background 1 1 1 --frontview_center 0.5 0.6283",
    "vase": "--prompt an image of a vase made of wicker --sigma 5.0 --n_normaugs 4 --n_augs 1 --normmincrop 0.1 "
            "--normmaxcrop 0.1 --geoloss --colordepth 2 --normdepth 2 --frontview_std 4 --lr_decay 0.9 --seed 131 "
            "--n_iter 1500 --learning_rate 0.0005 --background 1 1 1 --frontview_center 1.96349 0.6283",
    "alien_cobble": "--prompt an image of an alien made of cobblestone --sigma 5.0 --n_normaugs 4 --n_augs 1 "
                    "--normmincrop 0.1 --normmaxcrop 0.1 --geoloss --colordepth 2 --normdepth 2 --frontview_std 4 "
                    "--lr_decay 0.9 --seed 41 --n_iter 1500 --learning_rate 0.0005 --background 1 1 1 "
                    "--frontview_center 1.96349 0.6283",
    "alien_wood": "--prompt an image of an alien made of wood --sigma 5.0 --n_normaugs 4 --n_augs 1 --normmincrop 0.1 "
                  "--normmaxcrop 0.1 --geoloss --colordepth 2 --normdepth 2 --frontview_std 4 --lr_decay 0.9 "
                  "--seed 44 --n_iter 1500 --learning_rate 0.0005 --background 1 1 1 --frontview_center 1.96349 0.6283",
    "candle": "--prompt an image of a candle made of colorful crochet --sigma 5.0 --n_normaugs 4 --n_augs 1 "
              "--normmincrop 0.1 --normmaxcrop 0.1 --geoloss --colordepth 2 --normdepth 2 --frontview_std 4 "
              "--lr_decay 0.9 --seed 102 --n_iter 1500 --learning_rate 0.0005 --background 1 1 1 "
              "--frontview_center 1.96349 0.6283",
}
REFERENCE_DEFAULTS = {"learning_rate": 0.0005, "decay_step": 100, "n_views": 5, "depth": 4, "width": 256,
                      "normratio": 0.1, "frontview_center": (0.0, 0.0), "background": None}


def _reference_settings(command: str) -> tuple[str, dict]:
    """A demo command as the prompt and the settings it means here, each reference flag translated."""
    words, flags, key = shlex.split(command), {}, None
    for word in words:
        if word.startswith("--"):
            key = word[2:]
            flags[key] = []
        else:
            flags[key].append(word)
    number = lambda name: float(flags[name][0]) if name in flags else REFERENCE_DEFAULTS[name]  # noqa: E731
    assert "geoloss" in flags and flags["colordepth"] == flags["normdepth"]
    std = float(flags["frontview_std"][0])
    center = tuple(map(float, flags["frontview_center"])) if "frontview_center" in flags else (0.0, 0.0)
    # the reference renders on black when a demo gives no --background (its renderer's default)
    background = tuple(map(float, flags["background"])) if "background" in flags else (0.0, 0.0, 0.0)
    settings = {
        "sigma": float(flags["sigma"][0]), "n_augs": int(flags["n_augs"][0]),
        "local_augs": int(flags["n_normaugs"][0]), "displ_augs": int(flags["n_normaugs"][0]),  # --geoloss: its own draws
        "crop_scale": float(flags["normmaxcrop"][0]),  # the local crops' fixed scale
        "displ_crop_scale": float(flags["normmincrop"][0]),  # the displacement-only crops'
        "branch_depth": int(flags["colordepth"][0]), "depth": REFERENCE_DEFAULTS["depth"],
        "width": REFERENCE_DEFAULTS["width"], "n_frequencies": REFERENCE_DEFAULTS["width"],
        "max_displacement": REFERENCE_DEFAULTS["normratio"], "n_views": REFERENCE_DEFAULTS["n_views"],
        "view_sigma": (180 / std, 360 / std), "lr": number("learning_rate"), "lr_decay": float(flags["lr_decay"][0]),
        "lr_step": REFERENCE_DEFAULTS["decay_step"], "iterations": int(flags["n_iter"][0]),
        "seed": int(flags["seed"][0]), "progressive": "no_pe" not in flags, "standardize": "standardize" in flags,
        "symmetry": "z" if "symmetry" in flags else None,  # the reference folds |z|
        "anchor": (math.degrees(center[0]), math.degrees(center[1])), "background": background,
    }
    return " ".join(flags["prompt"]), settings


def _resolved(name, given=frozenset(), **changes):
    config = dataclasses.replace(StylizeConfig(mesh="m.obj", preset=name), **changes)
    return apply_preset(config, set(given))


def test_the_presets_are_the_demos_and_x_mesh_s_and_nothing_else():
    assert sorted(PRESETS) == sorted([*DEMOS, "xmesh"])


def test_the_xmesh_preset_is_x_mesh_s_training_script():
    """script/train.sh of xmu-xiaoma666/X-Mesh: --sigma 12 --n_normaugs 4 --n_augs 1 --normmincrop 0.1
    --normmaxcrop 0.4 --geoloss --frontview_std 4 --lr_decay 0.9 --seed 23 --n_iter 1200
    --learning_rate 0.0005 --standardize --no_pe --symmetry --background 1 1 1, its network."""
    config = _resolved("xmesh", prompt="a vase made of wicker")
    validate_config(config)
    net, aug, optim = config.network, config.augmentation, config.optimizer
    assert (net.sigma, net.progressive, net.standardize, net.symmetry) == (12.0, False, True, "z")
    assert (net.architecture, net.displacement, net.max_displacement, net.branch_depth) == ("xmesh", "free", 0.1, 2)
    assert (aug.n_augs, aug.local_augs, aug.displ_augs, aug.crop_scale, aug.displ_crop_scale) == (1, 4, 4, 0.4, 0.1)
    assert (optim.iterations, optim.seed, optim.lr, optim.lr_decay, optim.lr_step) == (1200, 23, 5e-4, 0.9, 100)
    assert config.views.view_sigma == (45.0, 90.0) and config.views.background == (1.0, 1.0, 1.0)
    assert config.prompt == "a vase made of wicker" and PRESETS["xmesh"].source == "xmu-xiaoma666/X-Mesh script/train.sh"


@pytest.mark.parametrize("name", sorted(DEMOS))
def test_every_preset_resolves_to_its_demo_command(name):
    prompt, expected = _reference_settings(DEMOS[name])
    config = _resolved(name)
    validate_config(config)
    values = {key: value for key, (_, value) in leaf_values(config).items()}
    for key, value in expected.items():
        assert values[key] == pytest.approx(value, abs=1e-3) if key == "anchor" else values[key] == value, key
    assert config.prompt == prompt and config.preset == name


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


def test_the_listing_s_flags_given_back_to_stylize_make_the_preset(tmp_path):
    """--list-presets prints, per preset, its prompt and the flags that differ from the defaults: typed on
    a command line without --preset, those flags give the preset's settings."""
    import cli
    from text2mesh.cli_flags import config_from_flags

    lines = describe_presets().splitlines()
    assert len(lines) == 2 * len(PRESETS)
    for name_line, flags_line in zip(lines[::2], lines[1::2]):
        name, described = name_line.split(": ", 1)
        prompt, source = described.rsplit("  [", 1)
        shown = "no prompt (give one)" if PRESETS[name].prompt is None else f'"{PRESETS[name].prompt}"'
        assert prompt == shown and source == f"{PRESETS[name].source}]" and flags_line.startswith("    ")
        arguments = cli.build_parser().parse_args(["stylize", "m.obj", *flags_line.split()])
        typed = config_from_flags(StylizeConfig, arguments, {"mesh": "m.obj"})
        values = {key: value for key, (_, value) in leaf_values(typed).items()}
        for key, expected in PRESETS[name].settings.items():
            assert values[key] == expected, (name, key)
