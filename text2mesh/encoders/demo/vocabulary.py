"""The words the demo encoder was trained on, and a check of prompts against them.

The demo encoder's captions use a closed vocabulary (colours, four patterns, smooth/bumpy and a
few object words); any other word has an untrained embedding and means nothing to it, so a prompt
such as "a vase made of wicker" would run and give an arbitrary colour without a word of why.
"""

from __future__ import annotations

import re
import warnings

from text2mesh.errors import EncoderError

__all__ = ["COLOURS", "PATTERNS", "MULTICOLOURED", "OBJECTS", "CONTENT_WORDS", "FUNCTION_WORDS", "check_demo_prompt",
           "describe_vocabulary"]

COLOURS: dict[str, tuple[float, float, float]] = {
    "red": (0.85, 0.08, 0.08),
    "orange": (0.97, 0.50, 0.05),
    "yellow": (0.96, 0.88, 0.10),
    "green": (0.12, 0.62, 0.18),
    "blue": (0.10, 0.24, 0.88),
    "purple": (0.50, 0.14, 0.72),
    "pink": (0.98, 0.55, 0.76),
    "brown": (0.45, 0.27, 0.11),
    "black": (0.05, 0.05, 0.05),
    "white": (0.96, 0.96, 0.96),
    "gray": (0.50, 0.50, 0.50),
}
"""Colour words and their prototype albedo (linear RGB in [0, 1])."""

PATTERNS = ("plain", "striped", "checkered", "spotted")
MULTICOLOURED = "multicoloured"
"""A style of random many-coloured noise: what a field that chases no colour word looks like."""
OBJECTS = ("sphere", "cube", "torus", "vase")

_PATTERN_WORDS = (*PATTERNS, "stripes", "checks", "spots")
_COLOUR_WORDS = (*COLOURS, "grey", "multicoloured", "multicolored", "colourful")
_SHAPE_WORDS = ("smooth", "bumpy")
_NOUNS = (*OBJECTS, "object", "shape")

CONTENT_WORDS = frozenset((*_COLOUR_WORDS, *_PATTERN_WORDS, *_SHAPE_WORDS, *_NOUNS))
"""Words of the demo encoder's captions that say something about the result."""

FUNCTION_WORDS = frozenset(("a", "an", "and", "with"))
"""Words of its captions that carry no content of their own."""


def describe_vocabulary() -> str:
    """One line naming what the demo encoder knows."""
    return (f"colours ({', '.join(_COLOUR_WORDS)}), patterns ({', '.join(_PATTERN_WORDS)}), "
            f"{' and '.join(_SHAPE_WORDS)}, and {', '.join(_NOUNS)}")


def check_demo_prompt(prompt: str, flag: str = "PROMPT", allow_unknown: bool = False) -> list[str]:
    """Warn about the words of ``prompt`` the demo encoder does not know; refuse a prompt with none it knows.

    Args:
        prompt: the text target.
        flag: how the user gave it, for the messages.
        allow_unknown: accept a prompt with no known word (only warn).

    Returns:
        The unknown words, in order (empty when every word is known).

    Raises:
        EncoderError: no word of ``prompt`` carries content the demo encoder knows, and
            ``allow_unknown`` is False.
    """
    if not prompt.strip():
        raise EncoderError(f"{flag} is empty: give a text such as \"a red vase\"")
    words = re.findall(r"[a-z]+", prompt.lower())
    unknown = [w for w in dict.fromkeys(words) if w not in CONTENT_WORDS and w not in FUNCTION_WORDS]
    if not any(w in CONTENT_WORDS for w in words) and not allow_unknown:
        raise EncoderError(f"{flag} {prompt!r}: the demo encoder knows none of its words; it knows "
                           f"{describe_vocabulary()} (--allow-unknown-words runs it anyway)")
    if unknown:
        warnings.warn(f"the demo encoder does not know {', '.join(repr(w) for w in unknown)} of {flag} {prompt!r}; "
                      f"they mean nothing to it (it knows {describe_vocabulary()})", UserWarning, stacklevel=2)
    return unknown
