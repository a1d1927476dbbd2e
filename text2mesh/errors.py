"""The project's user-facing exceptions.

A :class:`Text2MeshError` is a user mistake or an unmet precondition (a missing file, a bad flag,
absent weights). Its message is one line that names the file or flag and says how to fix it; the
CLI prints it without a traceback and exits with status 1.
"""

__all__ = ["Text2MeshError", "MeshError", "EncoderError", "ConfigError"]


class Text2MeshError(Exception):
    """Base class: one line naming the problem and the fix."""


class MeshError(Text2MeshError):
    """A mesh file cannot be read, repaired or written."""


class EncoderError(Text2MeshError):
    """An encoder (CLIP, demo, ONNX) cannot be loaded, exported or run."""


class ConfigError(Text2MeshError):
    """A flag or configuration value is invalid."""
