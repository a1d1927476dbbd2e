"""Dataclass configs as command-line flags; a field's docstring is its help text.

A config is a dataclass whose fields each carry a string literal right below them (the field's
docstring). :func:`add_config_arguments` turns the fields into ``argparse`` flags and
:func:`config_from_args` builds the dataclass back from the parsed namespace. Nested dataclass
fields are flattened, so every leaf field must have a unique name across the tree.

Flag naming: ``n_views`` -> ``--n-views``; a ``bool`` defaulting to ``True`` becomes
``--no-<name>``, one defaulting to ``False`` becomes ``--<name>``. ``metadata={"flag": "--views"}``
overrides the name; ``metadata={"choices": (...)}`` restricts values; ``tuple[float, float]``
fields take two values (``nargs=2``); ``metadata={"nargs": "+"}`` lets a ``tuple[float, ...]``
take one or more. ``"parse"`` names the function argparse reads the value with, ``"metavar"`` its
placeholder, ``"required": True`` makes the flag mandatory, and ``"positional": True`` makes the
field a positional argument instead of a flag. A ``bool`` field on by default documents what it
does; its ``"off"`` metadata is the help of its ``--no-<name>`` flag. ``"repeated": True`` on a
``tuple[tuple[str, str], ...]`` field makes a flag of two values that may be given several times
(``--region NAME PROMPT --region NAME PROMPT``), kept in order.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import textwrap
import types
import typing

__all__ = [
    "field_docs", "add_config_arguments", "config_from_args", "config_to_dict", "leaf_values", "flag_name",
    "given_fields", "leaf_fields",
]


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """Map each field of dataclass ``cls`` to the string literal written below it."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            source = textwrap.dedent(inspect.getsource(klass))
        except (OSError, TypeError):
            continue
        body = ast.parse(source).body[0].body
        for node, following in zip(body, body[1:]):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(following, ast.Expr)
                and isinstance(following.value, ast.Constant)
                and isinstance(following.value.value, str)
            ):
                docs[node.target.id] = " ".join(following.value.value.split())
    return docs


def _leaf_fields(cls: type):
    """Yield (field, resolved type, owner class) for every non-dataclass field, depth first."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        kind = hints[f.name]
        if dataclasses.is_dataclass(kind):
            yield from _leaf_fields(kind)
        else:
            yield f, kind, cls


def leaf_fields(cls: type) -> dict[str, tuple[dataclasses.Field, object]]:
    """Map each leaf field name of dataclass ``cls`` to ``(field, type)``, ``Optional`` removed."""
    return {f.name: (f, _strip_optional(kind)) for f, kind, _ in _leaf_fields(cls)}


def _strip_optional(kind):
    """``Optional[X]`` / ``X | None`` -> ``X``; anything else unchanged."""
    args = typing.get_args(kind)
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        if len(non_none) == 1:
            return non_none[0]
    return kind


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def flag_name(f: dataclasses.Field, kind) -> str:
    """The command-line flag of field ``f`` whose resolved type is ``kind``."""
    if f.metadata.get("flag"):
        return f.metadata["flag"]
    if _strip_optional(kind) is bool:
        return ("--no-" if _default(f) else "--") + f.name.replace("_", "-")
    return "--" + f.name.replace("_", "-")


def leaf_values(config) -> dict[str, tuple[str, object]]:
    """Map each leaf field name of a (nested) config instance to ``(flag, value)``."""
    values: dict[str, tuple[str, object]] = {}
    hints = typing.get_type_hints(type(config))
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(hints[f.name]):
            values.update(leaf_values(value))
        else:
            values[f.name] = (flag_name(f, hints[f.name]), value)
    return values


_GIVEN = "_config_fields_given"


def _record_given(namespace: argparse.Namespace, dest: str) -> None:
    given = getattr(namespace, _GIVEN, None)
    if given is None:
        given = set()
        setattr(namespace, _GIVEN, given)
    given.add(dest)


class _StoreGiven(argparse.Action):
    """``store``, remembering that the flag was on the command line."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        _record_given(namespace, self.dest)


class _AppendGiven(argparse.Action):
    """``append`` of one tuple per use onto a fresh tuple, remembering that the flag was on the command line."""

    def __call__(self, parser, namespace, values, option_string=None):
        if self.dest not in given_fields(namespace):
            setattr(namespace, self.dest, ())  # the first use replaces the default
        setattr(namespace, self.dest, (*getattr(namespace, self.dest), tuple(values)))
        _record_given(namespace, self.dest)


class _StoreConstGiven(argparse.Action):
    """``store_true`` / ``store_false``, remembering that the flag was on the command line."""

    def __init__(self, option_strings, dest, const, default=None, help=None):
        super().__init__(option_strings, dest, nargs=0, const=const, default=default, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, self.const)
        _record_given(namespace, self.dest)


def given_fields(namespace: argparse.Namespace) -> set[str]:
    """Names of the config fields whose flags were on the command line (not left at their default)."""
    return set(getattr(namespace, _GIVEN, ()))


def add_config_arguments(parser: argparse.ArgumentParser, cls: type, skip: tuple[str, ...] = ()) -> None:
    """Add one flag per leaf field of dataclass ``cls`` (nested dataclasses flattened).

    Args:
        parser: the parser (or argument group) to extend.
        cls: a dataclass type whose fields are documented by string literals.
        skip: field names that the caller handles itself (e.g. positional arguments).
    """
    for f, kind, owner in _leaf_fields(cls):
        if f.name in skip:
            continue
        help_text = field_docs(owner).get(f.name, "").replace("%", "%%")  # argparse formats help with %
        default = _default(f)
        if f.metadata.get("positional"):
            parser.add_argument(f.name, metavar=f.metadata.get("metavar", f.name.upper()),
                                nargs=f.metadata.get("nargs"), help=help_text)
            continue
        flag = flag_name(f, kind)
        kind = _strip_optional(kind)
        if kind is bool:
            if default and "off" in f.metadata:  # the --no-X flag's help says what turning it off does
                help_text = f.metadata["off"].replace("%", "%%")
            parser.add_argument(flag, dest=f.name, action=_StoreConstGiven, const=not default, default=default,
                                help=help_text)
            continue
        options: dict = {"dest": f.name, "default": default, "action": _StoreGiven}
        if f.metadata.get("repeated"):
            item_types = typing.get_args(typing.get_args(kind)[0])
            options.update(action=_AppendGiven, nargs=len(item_types), metavar=f.metadata.get("metavar"))
        elif typing.get_origin(kind) is tuple:
            item_types = typing.get_args(kind)
            options.update(nargs=f.metadata.get("nargs", len(item_types)), type=item_types[0])
            if "metavar" in f.metadata:
                options["metavar"] = f.metadata["metavar"]
        else:
            options["type"] = f.metadata.get("parse", kind)
            if kind is int or "metavar" in f.metadata:
                options["metavar"] = f.metadata.get("metavar", "N")
        if "choices" in f.metadata:
            options["choices"] = f.metadata["choices"]
        if f.metadata.get("required"):
            options["required"] = True
        shown = "" if default in (None, (), "") else f" (default: {default})"
        parser.add_argument(flag, help=help_text + shown, **options)


def config_from_args(cls: type, namespace: argparse.Namespace, **overrides):
    """Build dataclass ``cls`` (and its nested dataclasses) from parsed flags.

    Args:
        cls: the dataclass type given to :func:`add_config_arguments`.
        namespace: the parsed arguments.
        **overrides: values for fields that were not flags (e.g. positionals).
    """
    hints = typing.get_type_hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        kind = hints[f.name]
        if dataclasses.is_dataclass(kind):
            values[f.name] = config_from_args(kind, namespace, **overrides)
        elif f.name in overrides:
            values[f.name] = overrides[f.name]
        elif hasattr(namespace, f.name):
            value = getattr(namespace, f.name)
            values[f.name] = tuple(value) if isinstance(value, list) else value
    return cls(**values)


def config_to_dict(config) -> dict:
    """A JSON-ready dict of a (nested) config dataclass; tuples become lists."""
    return dataclasses.asdict(config)
