"""Where a command's documentation is: the last line of its ``--help``.

The docs are Markdown pages in the source repository's ``docs/`` folder, built into a site by
``make docs``. The link names the built page when this checkout has built the site (a ``file://``
address a terminal opens), and the Markdown page otherwise, which any Git host renders.
"""

from __future__ import annotations

from pathlib import Path

_CHECKOUT = Path(__file__).resolve().parents[1]
_SITE = _CHECKOUT / "docs" / "_build" / "html"


def docs_link(page: str) -> str:
    """The documentation line of one docs page.

    Args:
        page: the page's path inside ``docs/`` without its suffix, e.g. ``reference/cli/stylize``.
    """
    built = _SITE / f"{page}.html"
    if built.is_file():
        return f"documentation: {built.as_uri()}"
    source = f"docs/{page}.md"
    where = "" if (_CHECKOUT / source).is_file() else " in text2mesh's source repository"
    return f"documentation: {source}{where} (make docs builds the site)"
