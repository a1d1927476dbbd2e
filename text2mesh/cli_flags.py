"""Config dataclasses as command-line flags: the argparse flags of a config, and the config back from them.

A config is a dataclass whose fields each carry a string literal right below them (the field's
docstring, which is the flag's help). :func:`add_config_flags` adds one ``argparse`` flag per leaf
field and :func:`config_from_flags` builds the dataclass back from the parsed namespace;
:func:`flags_given` names the fields whose flags were on the command line. Nested dataclass fields
are flattened, so every leaf field must have a unique name across the tree.

Flag naming (:func:`~text2mesh.config_fields.flag_name`): ``n_views`` -> ``--n-views``; a ``bool``
defaulting to ``True`` becomes ``--no-<name>``, one defaulting to ``False`` becomes ``--<name>``. What a
field needs beyond that is its :class:`~text2mesh.config_fields.Setting` (made with ``setting(...)``):
``flag`` overrides the name, ``choices`` restricts values, ``parse`` is the function argparse reads the
value with, ``metavar`` its placeholder, ``required`` makes the flag mandatory and ``positional`` makes
the field a positional argument. ``tuple[float, float]`` fields take two values (``nargs=2``);
``nargs="+"`` lets a ``tuple[float, ...]`` take one or more. A ``bool`` field on by default documents
what it does; its ``off`` is the help of its ``--no-<name>`` flag. ``repeated`` on a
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
import typing
from collections.abc import Mapping

from text2mesh.config_dicts import config_from_leaves
from text2mesh.config_fields import field_default, flag_name, leaf_fields, setting_of, strip_optional, walk_leaves

__all__ = ["field_docs", "add_config_flags", "section_title", "config_from_flags", "flags_given", "leaf_values"]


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


def leaf_values(config) -> dict[str, tuple[str, object]]:
    """Map each leaf field name of a (nested) config instance to ``(flag, value)``."""
    values: dict[str, tuple[str, object]] = {}
    hints = typing.get_type_hints(type(config))  # annotations are strings under postponed evaluation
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
        if self.dest not in flags_given(namespace):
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


def flags_given(namespace: argparse.Namespace, cls: type | None = None) -> set[str]:
    """Names of the config fields whose flags were on the command line (not left at their default).

    Args:
        namespace: the parsed arguments.
        cls: only the leaf fields of this config (None: of every config whose flags the parser has).
    """
    given = set(getattr(namespace, _GIVEN, ()))
    return given if cls is None else {name for name in given if name in leaf_fields(cls)}


def add_config_flags(parser: argparse.ArgumentParser, cls: type, skip: tuple[str, ...] = ()) -> None:
    """Add one flag per leaf field of dataclass ``cls`` (nested dataclasses flattened).

    Args:
        parser: the parser (or argument group) to extend.
        cls: a dataclass type whose fields are documented by string literals.
        skip: field names that the caller handles itself (e.g. positional arguments).
    """
    for f, kind, owner in walk_leaves(cls):
        if f.name in skip:
            continue
        parser_of_field = _section_group(parser, owner)
        spec = setting_of(f)
        help_text = field_docs(owner).get(f.name, "").replace("%", "%%")  # argparse formats help with %
        default = field_default(f)
        if spec.positional:
            parser_of_field.add_argument(f.name, metavar=spec.metavar or f.name.upper(), nargs=spec.nargs, help=help_text)
            continue
        flag = flag_name(f, kind)
        kind = strip_optional(kind)
        if kind is bool:
            if default and spec.off is not None:  # the --no-X flag's help says what turning it off does
                help_text = spec.off.replace("%", "%%")
            parser_of_field.add_argument(flag, dest=f.name, action=_StoreConstGiven, const=not default, default=default,
                                help=help_text)
            continue
        parser_of_field.add_argument(flag, help=help_text + _shown_default(default),
                            **_value_options(f.name, kind, default, spec))


def section_title(owner: type) -> str:
    """The heading of a config section's flags in ``--help`` and the reference: its docstring's first line."""
    line = (owner.__doc__ or owner.__name__).strip().splitlines()[0].replace("``", "").rstrip(".")
    first_word = line.split()[0]
    return line if first_word.isupper() and len(first_word) > 1 else line[:1].lower() + line[1:]  # CLIP stays CLIP


def _section_group(parser, owner: type):
    """The argument group of ``owner``'s flags on ``parser``, made on first use (a group is given as it is)."""
    if not isinstance(parser, argparse.ArgumentParser):
        return parser
    title = section_title(owner)
    for group in parser._action_groups:
        if group.title == title:
            return group
    return parser.add_argument_group(title)


def _value_options(name: str, kind, default, spec) -> dict:
    """argparse's options of the flag of a field that takes a value (not a bool)."""
    options: dict = {"dest": name, "default": default, "action": _StoreGiven}
    if spec.repeated:
        item_types = typing.get_args(typing.get_args(kind)[0])
        options.update(action=_AppendGiven, nargs=len(item_types), metavar=spec.metavar)
    elif typing.get_origin(kind) is tuple:
        item_types = typing.get_args(kind)
        options.update(nargs=spec.nargs or len(item_types), type=item_types[0])
        if spec.metavar is not None:
            options["metavar"] = spec.metavar
    else:
        options["type"] = spec.parse or kind
        if kind is int or spec.metavar is not None:
            options["metavar"] = spec.metavar or "N"
    if spec.choices is not None:
        options["choices"] = spec.choices
    if spec.required:
        options["required"] = True
    return options


def _shown_default(default) -> str:
    return "" if default in (None, (), "") else f" (default: {default})"


def config_from_flags(cls: type, namespace: argparse.Namespace, overrides: Mapping | None = None):
    """Build dataclass ``cls`` (and its nested dataclasses) from parsed flags.

    Args:
        cls: the dataclass type given to :func:`add_config_flags`.
        namespace: the parsed arguments.
        overrides: values of fields that were not flags (e.g. positionals), by leaf name.

    Raises:
        ConfigError: a value not of its field's type.
    """
    return config_from_leaves(cls, {**vars(namespace), **(overrides or {})}, "the command line")
