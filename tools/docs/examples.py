"""The examples of the docs, as the tests read them: code blocks, the commands in them, images, links.

The pages follow one convention: a ```` ```console ```` block holds commands as a user types them
(each ``python cli.py ...`` or ``text2mesh ...`` line is parsed by the CLI's own parser in the
tests), a ```` ```text ```` block a synopsis with placeholders or an output, a ```` ```python ````
block a program the tests run.
"""

from __future__ import annotations

import re
import shlex
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
_FENCE = re.compile(r"^```(\S*)[^\n]*\n(.*?)^```", re.S | re.M)
_IMAGE = re.compile(r"!\[[^\]]*\]\(([^)\s]+)\)|<img [^>]*src=\"([^\"]+)\"")
_LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)")
_CLI = re.compile(r"^(?:python cli\.py|text2mesh)(?:\s|$)")


@dataclass(frozen=True)
class CodeBlock:
    """One fenced block of a page: its language tag, its text and the page line it starts on."""

    page: Path
    language: str
    text: str
    line: int

    @property
    def where(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def pages() -> list[Path]:
    """The README and every Markdown page of the docs, the build folder aside."""
    return [ROOT / "README.md", *sorted(p for p in DOCS.rglob("*.md") if "_build" not in p.parts)]


def code_blocks(page: Path, language: str | None = None) -> list[CodeBlock]:
    """The fenced blocks of ``page`` (only those tagged ``language`` when given)."""
    text = page.read_text()
    blocks = [CodeBlock(page, match.group(1), match.group(2), text.count("\n", 0, match.start()) + 1)
              for match in _FENCE.finditer(text)]
    return [block for block in blocks if language is None or block.language == language]


def block_texts(text: str, language: str) -> list[str]:
    """The bodies of the fenced blocks tagged ``language`` in Markdown ``text`` (a page or a part of one)."""
    return [match.group(2) for match in _FENCE.finditer(text) if match.group(1) == language]


def example_files(page: Path) -> dict[str, str]:
    """The files a page shows whole: each ```` ```{code-block} ```` with a ``:caption:``, by its caption."""
    files = {}
    for block in code_blocks(page, "{code-block}"):
        options, _, body = block.text.partition("\n\n")
        caption = re.search(r"^:caption: (\S+)$", options, re.M)
        if caption:
            files[caption.group(1)] = body
    return files


def commands(block: CodeBlock) -> list[list[str]]:
    """The CLI commands of a console block, each as its arguments after ``cli.py`` (or ``text2mesh``).

    A line ending in a backslash continues on the next; ``#`` starts a comment, as in a shell.
    """
    joined = block.text.replace("\\\n", " ")
    found = []
    for line in joined.splitlines():
        line = line.strip()
        if _CLI.match(line):
            words = shlex.split(line, comments=True)
            found.append(words[2:] if words[0] == "python" else words[1:])
    return found


def images(page: Path) -> list[tuple[str, Path]]:
    """Every picture ``page`` shows: ``(as written, the file it names)``."""
    text = page.read_text()
    return [(target, (page.parent / target).resolve()) for match in _IMAGE.finditer(text)
            for target in [match.group(1) or match.group(2)] if "://" not in target]


def links(page: Path) -> list[tuple[str, Path, str]]:
    """Every link of ``page`` to another file of the checkout: ``(as written, the file, its #anchor or "")``."""
    text = _FENCE.sub("", page.read_text())
    found = []
    for match in _LINK.finditer(text):
        target = match.group(1)
        if "://" in target or target.startswith(("mailto:", "#")):
            continue
        path, _, anchor = target.partition("#")
        found.append((target, (page.parent / path).resolve(), anchor))
    return found


def heading_anchors(page: Path) -> set[str]:
    """The anchors of ``page``'s headings as the site makes them (MyST's slugs, GitHub's too)."""
    text = _FENCE.sub("", page.read_text())
    anchors = set()
    for heading in re.findall(r"^#{1,6} (.+)$", text, re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")
        anchors.add(slug)
    return anchors
