"""The typed metadata of a config dataclass's fields: how each is spelled on the command line and
how resume and batch treat it.

A config field that needs more than a default is made with :func:`setting`, which stores one
:class:`Setting` in the field's metadata; every reader (the flag generator of
:mod:`text2mesh.cli_flags`, the resume and batch rules, the validators' messages) reads that object
through :func:`setting_of`. A misspelt option is then a ``TypeError`` when the class is defined, and
metadata written by hand is refused when it is read, instead of being silently ignored.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from dataclasses import dataclass
from typing import Callable

__all__ = ["RESUME_RULES", "Setting", "setting", "setting_of", "walk_leaves", "leaf_fields", "strip_optional", "field_default",
           "flag_name", "flag_of"]

RESUME_RULES = ("must match", "may change", "extends", "checked")
"""What ``--resume`` does with a setting given on its command line: refuse a value other than the
saved run's ("must match", every setting unless told otherwise), take it ("may change"), extend the
run with it ("extends"), or check it against the saved run by a rule of its own ("checked")."""

_KEY = "text2mesh.setting"
"""The one metadata key :func:`setting` writes."""


@dataclass(frozen=True)
class Setting:
    """How one config field is given and carried.

    Attributes:
        flag: its command-line flag when not ``--<name>`` (e.g. ``--views`` for ``n_views``).
        choices: the values it accepts (argparse refuses others).
        parse: the function argparse reads its value with (a malformed value is refused before anything runs).
        metavar: the value's placeholder in the help (a tuple names each of several values).
        nargs: argparse's ``nargs`` where the type does not imply it (``"+"`` for one or more).
        required: the flag must be given.
        positional: a positional argument instead of a flag.
        repeated: a ``tuple[tuple[str, str], ...]`` flag of two values that may be given several times.
        off: the help of a ``bool`` field's ``--no-<name>`` flag (what turning it off does).
        resume: one of :data:`RESUME_RULES`.
        batch_owned: a batch decides it for every job (a row may not set it).
        in_job_id: it makes a batch job another job (False: how a run is shown, left out of its id).
    """

    flag: str | None = None
    choices: tuple | None = None
    parse: Callable[[str], object] | None = None
    metavar: str | tuple[str, ...] | None = None
    nargs: str | None = None
    required: bool = False
    positional: bool = False
    repeated: bool = False
    off: str | None = None
    resume: str = "must match"
    batch_owned: bool = False
    in_job_id: bool = True

    def __post_init__(self) -> None:  # a mistake of the code that declares the setting, found when it is defined
        if self.resume not in RESUME_RULES:
            raise ValueError(f"resume={self.resume!r} is not one of {', '.join(RESUME_RULES)}")
        if self.flag is not None and not self.flag.startswith("--"):
            raise ValueError(f"flag={self.flag!r} must start with --")


_PLAIN = Setting()


def setting(default=dataclasses.MISSING, *, default_factory=dataclasses.MISSING, flag: str | None = None,
            choices: tuple | None = None, parse: Callable[[str], object] | None = None,
            metavar: str | tuple[str, ...] | None = None, nargs: str | None = None, required: bool = False,
            positional: bool = False, repeated: bool = False, off: str | None = None, resume: str = "must match",
            batch_owned: bool = False, in_job_id: bool = True):
    """A dataclass field carrying a :class:`Setting` (the options are its attributes).

    Args:
        default: the field's default.
        default_factory: or the function that makes it.
        flag, choices, parse, metavar, nargs, required, positional, repeated, off, resume, batch_owned,
            in_job_id: the :class:`Setting`.
    """
    spec = Setting(flag=flag, choices=choices, parse=parse, metavar=metavar, nargs=nargs, required=required,
                   positional=positional, repeated=repeated, off=off, resume=resume, batch_owned=batch_owned,
                   in_job_id=in_job_id)
    return dataclasses.field(default=default, default_factory=default_factory, metadata={_KEY: spec})


def setting_of(f: dataclasses.Field) -> Setting:
    """The :class:`Setting` of field ``f`` (the plain one when it was made without :func:`setting`).

    Raises:
        TypeError: ``f`` carries metadata not written by :func:`setting` (a hand-written dict is never read).
    """
    if _KEY in f.metadata:
        return f.metadata[_KEY]
    if f.metadata:
        raise TypeError(f"field {f.name!r} has metadata {dict(f.metadata)!r}; declare it with setting(...)")
    return _PLAIN


def strip_optional(kind):
    """``Optional[X]`` / ``X | None`` -> ``X``; anything else unchanged."""
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        non_none = [a for a in typing.get_args(kind) if a is not type(None)]
        if len(non_none) == 1:
            return non_none[0]
    return kind


def field_default(f: dataclasses.Field):
    """The default of field ``f`` (a fresh one from its factory; None without either)."""
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


@functools.cache
def _hints(cls: type) -> dict:
    return typing.get_type_hints(cls)  # annotations are strings under postponed evaluation


def walk_leaves(cls: type):
    """Yield ``(field, resolved type, owner class)`` for every non-dataclass field of ``cls``, depth first."""
    hints = _hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            yield from walk_leaves(hints[f.name])
        else:
            yield f, hints[f.name], cls


def leaf_fields(cls: type) -> dict[str, tuple[dataclasses.Field, object]]:
    """Map each leaf field name of dataclass ``cls`` to ``(field, type without Optional)``.

    Nested dataclass fields are followed, so a leaf's name must be unique across the tree.
    """
    return {f.name: (f, strip_optional(kind)) for f, kind, _ in walk_leaves(cls)}


def flag_name(f: dataclasses.Field, kind) -> str:
    """The command-line flag of field ``f`` whose resolved type is ``kind``.

    ``n_views`` -> ``--n-views``; a ``bool`` defaulting to True is ``--no-<name>``; a
    :class:`Setting`'s ``flag`` overrides the name.
    """
    spec = setting_of(f)
    if spec.flag:
        return spec.flag
    if strip_optional(kind) is bool:
        return ("--no-" if field_default(f) else "--") + f.name.replace("_", "-")
    return "--" + f.name.replace("_", "-")


def flag_of(cls: type, name: str) -> str:
    """The flag of field ``name`` of dataclass ``cls``: what a message about its value names, so that
    a renamed flag cannot leave a message behind (a bool's is the flag that changes it, ``--no-crop``)."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    return flag_name(f, _hints(cls)[name])
