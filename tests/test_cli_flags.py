import argparse
import dataclasses

import pytest

from text2mesh.cli_flags import add_config_flags, config_from_flags, field_docs, flags_given, leaf_values
from text2mesh.config_fields import setting


@dataclasses.dataclass
class Inner:
    sigma: float = 5.0
    """Standard deviation of the Fourier feature matrix."""
    crop: bool = True
    """Use the local crop augmentation."""


@dataclasses.dataclass
class Outer:
    inner: Inner = dataclasses.field(default_factory=Inner)
    n_views: int = setting(5, flag="--views")
    """Views rendered per iteration."""
    anchor: tuple[float, float] | None = None
    """Anchor view as azimuth and elevation in degrees."""
    color_only: bool = False
    """Optimise colours only."""
    mode: str = setting("a", choices=("a", "b"))
    """A mode."""


def _parse(argv):
    parser = argparse.ArgumentParser()
    add_config_flags(parser, Outer)
    return config_from_flags(Outer, parser.parse_args(argv))


def test_field_docstrings_become_help():
    assert field_docs(Outer)["n_views"] == "Views rendered per iteration."
    parser = argparse.ArgumentParser()
    add_config_flags(parser, Outer)
    assert "Fourier feature" in parser.format_help()


def test_defaults_and_flags_round_trip():
    assert _parse([]) == Outer()
    config = _parse(["--views", "3", "--no-crop", "--sigma", "2", "--anchor", "10", "20", "--color-only"])
    assert config.n_views == 3 and config.inner.crop is False and config.inner.sigma == 2.0
    assert config.anchor == (10.0, 20.0) and config.color_only is True


def test_choices_are_enforced():
    with pytest.raises(SystemExit):
        _parse(["--mode", "c"])


def test_flags_given_are_the_flags_on_the_command_line_even_at_their_default():
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    add_config_flags(sub.add_parser("run"), Outer)
    assert flags_given(parser.parse_args(["run"])) == set()
    args = parser.parse_args(["run", "--views", "5", "--no-crop", "--anchor", "1", "2", "--color-only"])
    assert flags_given(args) == {"n_views", "crop", "anchor", "color_only"}
    assert config_from_flags(Outer, args).n_views == 5 and config_from_flags(Outer, args).inner.crop is False


def test_leaf_values_name_each_field_by_its_flag():
    values = leaf_values(Outer(n_views=3))
    assert values["n_views"] == ("--views", 3) and values["crop"] == ("--no-crop", True)
    assert values["color_only"] == ("--color-only", False) and values["sigma"] == ("--sigma", 5.0)


@dataclasses.dataclass
class WithPairs:
    regions: tuple[tuple[str, str], ...] = setting((), flag="--region", repeated=True, metavar=("NAME", "PROMPT"))
    """A part and its prompt."""


def test_a_repeated_pair_flag_keeps_every_use_in_order():
    parser = argparse.ArgumentParser()
    add_config_flags(parser, WithPairs)
    args = parser.parse_args(["--region", "seat", "a red seat", "--region", "@legs.txt", "wooden legs"])
    assert config_from_flags(WithPairs, args).regions == (("seat", "a red seat"), ("@legs.txt", "wooden legs"))
    assert flags_given(args) == {"regions"}
    untouched = parser.parse_args([])
    assert config_from_flags(WithPairs, untouched).regions == () and flags_given(untouched) == set()
    assert "--region NAME PROMPT" in parser.format_help()
    with pytest.raises(SystemExit):
        parser.parse_args(["--region", "seat"])  # a name without its prompt


def test_the_flags_given_of_one_config_leave_out_the_others():
    parser = argparse.ArgumentParser()
    add_config_flags(parser, Outer)
    add_config_flags(parser, WithPairs)
    args = parser.parse_args(["--views", "2", "--region", "seat", "red"])
    assert flags_given(args) == {"n_views", "regions"} and flags_given(args, WithPairs) == {"regions"}
