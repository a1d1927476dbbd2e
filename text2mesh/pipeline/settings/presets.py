"""The reference implementation's demo settings, and X-Mesh's, by name (``stylize --preset NAME``).

Each preset holds every setting its demo script gives (``demo/run_*.sh`` of threedle/text2mesh,
sigma 5, 1 + 4 + 4 augmentation draws, 10% crops, branch depth 2, lr 5e-4 x0.9 every 100 steps,
1500 iterations, view std 4 = 45 / 90 degrees) and its prompt as the default prompt; the user
brings the mesh. Anchors are converted from the scripts' radians to degrees; the reference's
cameras sit at ``r (cos e cos a, sin e, cos e sin a)`` looking at the origin with +y up, as ours
do, so the same numbers look at the same side. Seeds are the scripts', but they cannot reproduce
the reference's random numbers (other generators, other draw order).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from text2mesh.cli_flags import leaf_values
from text2mesh.errors import ConfigError
from text2mesh.pipeline.settings.stylize import StylizeConfig

__all__ = ["Preset", "PRESETS", "apply_preset", "describe_presets"]


@dataclass(frozen=True)
class Preset:
    """One demo's settings.

    Attributes:
        prompt: the demo's prompt (used when no PROMPT is given); None: the user gives one.
        settings: leaf setting name -> value (the names of :class:`StylizeConfig`'s fields).
        source: the script the settings come from (``--list-presets`` shows it).
    """

    prompt: str | None
    settings: dict
    source: str = "threedle/text2mesh demo/run_*.sh"


def _anchor(azimuth_rad: float, elevation_rad: float) -> tuple[float, float]:
    return (round(math.degrees(azimuth_rad), 4), round(math.degrees(elevation_rad), 4))


_WHITE, _BLACK = (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)
_FRONT = _anchor(1.96349, 0.6283)

_COMMON = {
    "sigma": 5.0, "n_frequencies": 256, "width": 256, "depth": 4, "branch_depth": 2, "max_displacement": 0.1,
    "progressive": True, "standardize": False, "symmetry": None, "n_views": 5, "view_sigma": (45.0, 90.0),
    "camera_distance": 2.0, "frame": "sphere", "n_augs": 1, "local_augs": 4, "displ_augs": 4,
    "crop_scale": 0.1, "displ_crop_scale": 0.1, "lr": 5e-4, "lr_decay": 0.9, "lr_step": 100, "iterations": 1500,
}


# the person demos: sharper features, wider local crops, standardized and z-folded input, no encoding ramp
_PERSON = {"sigma": 12.0, "crop_scale": 0.4, "standardize": True, "progressive": False, "symmetry": "z"}


def _preset(prompt: str, anchor, background, seed: int, **changes) -> Preset:
    return Preset(prompt, {**_COMMON, "anchor": anchor, "background": background, "seed": seed, **changes})


# X-Mesh's script/train.sh (xmu-xiaoma666/X-Mesh), run on each MIT-30 mesh and prompt: the person demos'
# input (sigma 12, standardized, z-folded, no ramp), 1 full and 4 + 4 cropped draws (--n_normaugs 4
# --geoloss), local crops 0.4 (--normmaxcrop) and displacement crops 0.1 (--normmincrop), view std 4,
# seed 23, 1200 iterations, its field with free displacements. Its views centre on (0, 0)
# (--frontview_center's default), the +x side here as the ninja's; no prompt (it has one per mesh).
_XMESH = Preset(None, {
    **_COMMON, "sigma": 12.0, "iterations": 1200, "seed": 23, "progressive": False, "standardize": True,
    "symmetry": "z", "n_augs": 1, "local_augs": 4, "displ_augs": 4, "crop_scale": 0.4, "displ_crop_scale": 0.1,
    "view_sigma": (45.0, 90.0), "lr": 5e-4, "lr_decay": 0.9, "lr_step": 100, "anchor": (0.0, 0.0),
    "background": _WHITE, "architecture": "xmesh", "displacement": "free",
}, "xmu-xiaoma666/X-Mesh script/train.sh")


PRESETS: dict[str, Preset] = {
    "alien_cobble": _preset("an image of an alien made of cobblestone", _FRONT, _WHITE, 41),
    "alien_wood": _preset("an image of an alien made of wood", _FRONT, _WHITE, 44),
    "candle": _preset("an image of a candle made of colorful crochet", _FRONT, _WHITE, 102),
    "vase": _preset("an image of a vase made of wicker", _FRONT, _WHITE, 131),
    "lamp": _preset("an image of a lamp made of brick", _FRONT, _BLACK, 78942387),
    "horse": _preset("an image of a horse in an astronaut suit", _anchor(5.4, 0.4), _BLACK, 48240889),
    "shoe": _preset("an image of a shoe made of cactus", _anchor(0.5, 0.6283), _WHITE, 11),
    "ninja": _preset("a 3D rendering of a ninja in unreal engine", (0.0, 0.0), _WHITE, 29, **_PERSON),
    "hulk": _preset("a 3D rendering of the Hulk in unreal engine", (0.0, 0.0), _WHITE, 23, **_PERSON),
    "xmesh": _XMESH,
}
"""The demos of the reference implementation (the shoe and alien meshes are not in its repository), and
X-Mesh's training script (``xmesh``, which brings no prompt)."""


def _replace_leaves(config, values: dict):
    """``config`` with the leaf fields named in ``values`` replaced (nested dataclasses followed)."""
    changes = {}
    for f in dataclasses.fields(config):
        current = getattr(config, f.name)
        if dataclasses.is_dataclass(current):
            changes[f.name] = _replace_leaves(current, values)
        elif f.name in values:
            changes[f.name] = values[f.name]
    return dataclasses.replace(config, **changes)


def apply_preset(config, given: set[str]):
    """``config`` (a StylizeConfig) with its preset's settings, except those in ``given``.

    Args:
        config: the settings; ``config.preset`` names the preset (None: returned unchanged).
        given: names of the settings set explicitly; they win over the preset.

    Raises:
        ConfigError: an unknown preset name.
    """
    if config.preset is None:
        return config
    if config.preset not in PRESETS:
        raise ConfigError(f"--preset {config.preset!r} is not a preset; choose one of {', '.join(PRESETS)} "
                          f"(--list-presets shows their settings)")
    preset = PRESETS[config.preset]
    known = leaf_values(config)
    values = {name: value for name, value in preset.settings.items() if name not in given}
    unknown = set(values) - set(known)
    if unknown:  # a preset that names a setting this version lacks is a bug here, not a user mistake
        raise RuntimeError(f"preset {config.preset} names unknown settings {sorted(unknown)}")
    config = _replace_leaves(config, values)
    if config.prompt is None and "prompt" not in given and config.image is None:
        config = dataclasses.replace(config, prompt=preset.prompt)
    return config


def describe_presets() -> str:
    """One block per preset: its prompt and the settings that differ from the defaults."""
    defaults = leaf_values(StylizeConfig())
    blocks = []
    for name, preset in PRESETS.items():
        flags = []
        for setting, value in preset.settings.items():
            flag, default = defaults[setting]
            if value == default:
                continue
            if isinstance(value, bool):
                flags.append(flag)
            else:
                # every digit the preset holds, so that the listing typed back gives the same run
                shown = " ".join(f"{v:.10g}" for v in value) if isinstance(value, tuple) else str(value)
                flags.append(f"{flag} {shown}")
        prompt = "no prompt (give one)" if preset.prompt is None else f"\"{preset.prompt}\""
        blocks.append(f"{name}: {prompt}  [{preset.source}]\n    {' '.join(flags)}")
    return "\n".join(blocks)
