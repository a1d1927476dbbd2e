"""Silencing third-party root-logger chatter that would otherwise reach users' terminals."""

from __future__ import annotations

import contextlib
import logging
import os

__all__ = ["quiet_package_logs"]


@contextlib.contextmanager
def quiet_package_logs(package):
    """Drop log records emitted from ``package``'s source files while the block runs.

    open_clip and onnxruntime's quantizer log through the root logger (e.g. "initialized
    randomly" right before we load the weights ourselves), which a logger level cannot target.
    """
    package_dir = os.path.dirname(package.__file__)

    def keep(record: logging.LogRecord) -> bool:
        return not record.pathname.startswith(package_dir)

    root = logging.getLogger()
    root.addFilter(keep)
    try:
        yield
    finally:
        root.removeFilter(keep)
