"""Names of a package resolved on first use (PEP 562), so that importing it stays cheap."""

from __future__ import annotations

import importlib


def lazy_exports(package: str, homes: dict[str, str], namespace: dict):
    """The ``__getattr__`` and ``__dir__`` of ``package`` for names that live in other modules.

    Args:
        package: the package's ``__name__``, for the error message.
        homes: exported name -> the module that defines it.
        namespace: the package's ``globals()``; a resolved name is cached there.

    Returns:
        ``(__getattr__, __dir__)`` to assign in the package.
    """

    def __getattr__(name: str):
        if name in homes:
            value = getattr(importlib.import_module(homes[name]), name)
            namespace[name] = value
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(homes))

    return __getattr__, __dir__
