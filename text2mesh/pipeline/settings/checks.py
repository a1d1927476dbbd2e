"""The checks a config's ``validate`` makes of one setting, each message naming the setting's flag.

The flag is derived from the field (:func:`~text2mesh.config_fields.flag_of`), never written by
hand, so a renamed flag cannot leave a message that names the old one.
"""

from __future__ import annotations

import math

from text2mesh.config_fields import flag_of
from text2mesh.errors import ConfigError

__all__ = ["flag", "check_positive", "check_count", "check_fraction", "check_choice"]


def flag(config, name: str) -> str:
    """The flag of setting ``name`` of ``config`` (a config dataclass or its type)."""
    return flag_of(config if isinstance(config, type) else type(config), name)


def check_positive(config, name: str, kind: type = int) -> None:
    """Raise ConfigError unless setting ``name`` of ``config`` is a positive ``kind`` (int or float)."""
    value = getattr(config, name)
    if not isinstance(value, kind) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"{flag(config, name)} must be a positive {'integer' if kind is int else 'number'}, "
                          f"got {value!r}")


def check_count(config, name: str) -> None:
    """Raise ConfigError unless setting ``name`` of ``config`` is an integer >= 0."""
    value = getattr(config, name)
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise ConfigError(f"{flag(config, name)} must be an integer >= 0, got {value!r}")


def check_fraction(config, name: str) -> None:
    """Raise ConfigError unless setting ``name`` of ``config`` is a fraction of the image area in (0, 1]."""
    value = getattr(config, name)
    if not (isinstance(value, float) and math.isfinite(value) and 0 < value <= 1):
        raise ConfigError(f"{flag(config, name)} must be a fraction of the image area in (0, 1], got {value!r}")


def check_choice(config, name: str, choices: tuple, shown: str | None = None) -> None:
    """Raise ConfigError unless setting ``name`` of ``config`` is one of ``choices`` (listed as ``shown``)."""
    value = getattr(config, name)
    if value not in choices:
        raise ConfigError(f"{flag(config, name)} must be one of {shown or ', '.join(choices)}, got {value!r}")
