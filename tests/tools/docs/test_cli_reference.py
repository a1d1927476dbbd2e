"""The command-line reference: generated from the parser the config dataclasses build, committed, complete."""

import argparse
import re

import pytest

import cli
from tools.docs import cli_reference
from tools.docs.cli_reference import DEFAULT_OUT, command_page, main, reference_pages, subcommands, write_reference


@pytest.fixture(scope="module")
def parser() -> argparse.ArgumentParser:
    return cli_reference._parser()


def test_the_committed_pages_are_what_the_code_generates(parser):
    """A field docstring edited without ``make docs`` (or a flag added) fails here, naming the page."""
    generated = reference_pages(parser)
    committed = {path.name: path.read_text() for path in DEFAULT_OUT.glob("*.md")}
    assert sorted(committed) == sorted(generated)
    stale = [name for name, text in generated.items() if committed[name] != text]
    assert stale == [], f"run make docs (or python tools/docs/cli_reference.py): {stale} differ from the code"


def test_every_flag_that_help_lists_is_in_its_page(parser, monkeypatch):
    pages = reference_pages(parser)
    monkeypatch.setenv("COLUMNS", "10000")  # --help unwrapped: a wrapped line would split a flag at its hyphen
    for name, (_, sub) in subcommands(parser).items():
        listed = set(re.findall(r"(?<![\w-])--?[a-zA-Z][\w-]*", sub.format_help()))
        page = pages[f"{name}.md"]
        in_page = set(re.findall(r"(?<![\w-])--?[a-zA-Z][\w-]*", page))
        assert listed - in_page == set(), name
        for action in sub._actions:
            for option in action.option_strings:
                assert f"`{option}" in page or f", {option}" in page, (name, option)  # in a flag cell


def test_a_flag_has_its_setting_its_help_and_its_section(parser):
    page = reference_pages(parser)["stylize.md"]
    row = next(line for line in page.splitlines() if line.startswith("| `--views N`"))
    assert row.endswith("| `n_views` |")  # the field behind --views, a batch row's column
    assert "Views rendered per iteration" in row and "(default: 5)" in row
    section = page.split("## Which views are rendered each iteration", 1)[1].split("\n## ", 1)[0]
    assert "`--views N`" in section and "`--iterations N`" not in section
    assert "\n## Options\n" in page and "`--list-presets`" in page.split("\n## Options\n", 1)[1].split("\n## ")[0]


def test_table_cells_survive_markdown(parser):
    """A help text's bar, angle brackets or star would break the table or vanish as HTML."""
    sub = argparse.ArgumentParser(prog="demo")
    sub.add_argument("--a", help="one | two <three> *four*")
    page = command_page("demo", "a demo", sub)
    row = next(line for line in page.splitlines() if line.startswith("| `--a A`"))
    assert "one \\| two &lt;three&gt; \\*four\\*" in row
    assert row.count(" | ") == 1  # two cells: the flag and its help


def test_the_pages_do_not_depend_on_the_terminal_width(parser, monkeypatch):
    monkeypatch.setenv("COLUMNS", "40")
    narrow = reference_pages(parser)
    monkeypatch.setenv("COLUMNS", "300")
    assert reference_pages(parser) == narrow


def test_write_reference_replaces_stale_pages(tmp_path):
    (tmp_path / "gone.md").write_text("a command that no longer exists")
    written = write_reference(tmp_path)
    assert not (tmp_path / "gone.md").exists()
    assert {path.name for path in written} == {path.name for path in tmp_path.iterdir()}
    assert "[`stylize`](stylize.md)" in (tmp_path / "index.md").read_text()


def test_every_help_ends_with_its_docs_page():
    parser = cli.build_parser()
    assert parser.format_help().rstrip().splitlines()[-1].startswith("documentation: ")
    for name, (_, sub) in subcommands(parser).items():
        last = " ".join(sub.format_help().rstrip().split("\n\n")[-1].split())
        assert last.startswith("documentation: ") and f"reference/cli/{name}." in last, (name, last)
        assert (DEFAULT_OUT / f"{name}.md").is_file()


def test_an_out_that_is_a_file_is_one_error_line_and_exit_2(tmp_path, capsys):
    taken = tmp_path / "pages"
    taken.write_text("not a folder")
    assert main(["--out", str(taken)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: cannot write the reference pages into {taken}")
    assert taken.read_text() == "not a folder"
