"""The run's settings: which checks need only the values, and the warning on a run too short to show a style."""

import dataclasses

import pytest

from text2mesh.errors import ConfigError
from text2mesh.pipeline.settings.stylize import FieldConfig, OptimConfig, StylizeConfig, short_run_warning


def _run(**optimizer) -> StylizeConfig:
    return StylizeConfig(mesh="m.obj", prompt="a red vase", optimizer=OptimConfig(**optimizer))


def test_values_are_checked_without_the_mesh_or_target_a_preset_or_resumed_run_supplies():
    resumed = StylizeConfig(resume="somewhere")  # no mesh, no prompt: they come from the saved run
    resumed.validate_values()
    with pytest.raises(ConfigError, match="no target"):
        resumed.validate()
    for bad, message in ((OptimConfig(iterations=-5), "--iterations must be a positive integer, got -5"),
                         (OptimConfig(lr=float("nan")), "--lr must be a positive number, got nan")):
        with pytest.raises(ConfigError, match=message):
            dataclasses.replace(resumed, optimizer=bad).validate_values()
    with pytest.raises(ConfigError, match="--max-faces must be a positive integer"):
        StylizeConfig(max_faces=0).validate_values()


def test_the_default_recipe_warns_below_the_70_iterations_a_pattern_needs_with_or_without_the_ramp():
    line = short_run_warning(_run(iterations=40))
    assert line == ("--iterations 40 at --lr 0.0005 is too short to show a style: it starts gray and flat and tints "
                    "it uniformly first; a pattern or relief shows after about 70 iterations at this rate: give "
                    "--iterations 70 or more")
    ramp_off = dataclasses.replace(_run(iterations=40), network=FieldConfig(progressive=False))
    assert short_run_warning(ramp_off) == line
    assert short_run_warning(_run(iterations=69)) is not None
    assert short_run_warning(_run(iterations=70)) is None and short_run_warning(_run()) is None


def test_the_threshold_follows_the_learning_rate_schedule():
    # a tenth of the rate: 0.035 of summed rate over decays of 0.9 every 100 iterations
    assert "after about 410 iterations" in short_run_warning(_run(iterations=400, lr=1e-4))
    assert short_run_warning(_run(iterations=410, lr=1e-4)) is None
    assert "after about 70 iterations" in short_run_warning(_run(iterations=40, lr=1e-3))  # measured: no sooner
    never = short_run_warning(_run(iterations=5000, lr=1e-6))  # the schedule decays before it gets there
    assert never.endswith("decays before a pattern or relief can show; raise --lr")
    # free per-vertex colours move at most lr a step: 0.08 of summed rate for a 0.04 change of the colour
    free = dataclasses.replace(_run(iterations=100), network=FieldConfig(field=False))
    assert "after about 167 iterations" in short_run_warning(free)
