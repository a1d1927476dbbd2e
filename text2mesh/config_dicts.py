"""Config dataclasses to and from plain values: the one rebuild of a nested config.

:func:`config_from_dict` rebuilds a config (dataclasses inside dataclasses: a StylizeConfig with its
FieldConfig, ViewConfig, ...; a command's config; a record's parts) from the JSON layout that
:func:`config_to_dict` writes; :func:`config_from_leaves` from flat values by leaf name (parsed flags,
a batch job's settings). Both check each value against its field's annotation, so an unknown key or
a value of the wrong type is one :class:`~text2mesh.errors.ConfigError`, not a config that fails later.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping

from text2mesh.errors import ConfigError

__all__ = ["config_from_dict", "config_from_leaves", "config_to_dict"]


def config_to_dict(config) -> dict:
    """A JSON-ready dict of a (nested) config dataclass (tuples become lists once written as JSON)."""
    return dataclasses.asdict(config)


def config_from_dict(cls: type, data: Mapping, where: str = "the settings"):
    """Rebuild dataclass ``cls`` and the dataclasses nested in it from a dict of JSON values.

    Keys left out keep their defaults; lists become tuples where the field is a tuple, and an
    integer is taken for a ``float`` field.

    Args:
        cls: the config dataclass.
        data: field name -> value (a nested dataclass's value is a dict of its fields, or an instance).
        where: what holds the values, the start of an error message (a file, a batch row).

    Raises:
        ConfigError: a key that is no field of its dataclass, a value not of its field's type, or a
            required field left out.
    """
    return _build(cls, data, where, "")


def config_from_leaves(cls: type, values: Mapping, where: str = "the settings"):
    """Rebuild dataclass ``cls`` from flat values by leaf name (leaf names are unique across the tree).

    Names that are no leaf of ``cls`` are not read (a namespace of parsed flags holds others too);
    leaves left out keep their defaults.

    Raises:
        ConfigError: a value not of its field's type (:func:`config_from_dict`).
    """
    return config_from_dict(cls, _nested(cls, values), where)


def _nested(cls: type, values: Mapping) -> dict:
    """The leaves of ``cls`` in ``values``, laid out as :func:`config_to_dict` writes them."""
    hints = typing.get_type_hints(cls)
    nested = {}
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            nested[f.name] = _nested(hints[f.name], values)
        elif f.name in values:
            nested[f.name] = values[f.name]
    return nested


def _build(cls: type, data, where: str, path: str):
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: {path.rstrip('.') or cls.__name__} must be a mapping of settings, got {data!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    values = {}
    for key, value in data.items():
        if key not in fields:
            raise ConfigError(f"{where}: unknown setting {path}{key!r}; this version of text2mesh has none such "
                              f"(drop it, or use the version that wrote it)")
        values[key] = _value(value, hints[key], where, f"{path}{key}")
    missing = [name for name, f in fields.items() if name not in values
               and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ConfigError(f"{where}: no {path}{missing[0]}; give it")
    return cls(**values)


_KIND_WORDS = {bool: "true or false", int: "an integer", float: "a number", str: "a text", dict: "a mapping",
               list: "a list", tuple: "a list"}


def _value(value, kind, where: str, name: str):
    """``value`` as a value of annotation ``kind`` (lists as tuples, an int as a float); ConfigError otherwise."""
    converted = _convert(value, kind, where, name)
    if converted is _WRONG:
        raise ConfigError(f"{where}: {name} must be {_described(kind)}, got {value!r}")
    return converted


_WRONG = object()


def _convert(value, kind, where: str, name: str):
    """``value`` as annotation ``kind``, or ``_WRONG``."""
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if kind is typing.Any or isinstance(kind, typing.TypeVar):
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None:
            return None if type(None) in args else _WRONG
        for arm in (a for a in args if a is not type(None)):
            converted = _convert(value, arm, where, name)
            if converted is not _WRONG:
                return converted
        return _WRONG
    if dataclasses.is_dataclass(kind):
        return _build(kind, value, where, f"{name}.")  # its own message names the key inside
    if kind is bool:
        return value if isinstance(value, bool) else _WRONG
    if kind is int:
        return value if isinstance(value, int) and not isinstance(value, bool) else _WRONG
    if kind is float:
        return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else _WRONG
    if kind is str:
        return value if isinstance(value, str) else _WRONG
    if origin is tuple or kind is tuple:
        if not isinstance(value, (list, tuple)):
            return _WRONG
        items = [args[0] if len(args) == 2 and args[1] is Ellipsis else
                 (args[i] if i < len(args) else typing.Any) for i in range(len(value))] if args else None
        # a fixed tuple's length is the validator's to check: it names the values it takes
        converted = tuple(value) if items is None else tuple(_convert(v, k, where, name) for v, k in zip(value, items))
        return _WRONG if any(item is _WRONG for item in converted) else converted
    if origin is list or kind is list:
        if not isinstance(value, (list, tuple)):
            return _WRONG
        converted = [_convert(v, args[0], where, name) for v in value] if args else list(value)
        return _WRONG if any(item is _WRONG for item in converted) else converted
    if origin is dict or kind is dict:
        return value if isinstance(value, Mapping) else _WRONG
    return value  # a type the JSON layout does not constrain (a function, a tensor): taken as given


def _described(kind) -> str:
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin in (typing.Union, types.UnionType):
        arms = [_described(a) for a in args if a is not type(None)]
        return " or ".join(arms) + (" or null" if type(None) in args else "")
    if origin is tuple and args and args[-1] is not Ellipsis:
        return f"a list of {len(args)} values"
    return _KIND_WORDS.get(origin or kind, getattr(kind, "__name__", str(kind)))
