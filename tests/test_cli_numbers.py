"""Every numeric flag of every subcommand, walked with nan, inf, negative, zero and fractional values.

A value a flag does not accept must end the command with a non-zero status and one line on stderr
naming the flag, without a traceback and without creating any file or folder.
"""

from __future__ import annotations

import re

import pytest

import cli
from tests.common import procedural
from text2mesh.io import mesh_from_arrays, save_mesh

BAD_VALUES = ("nan", "inf", "-1", "0", "1.5")

# flag -> (number of values it takes, the values of BAD_VALUES it accepts)
STYLIZE = {
    "--max-faces": (1, ()), "--subdivide": (1, ("0",)), "--max-edge-length": (1, ("1.5",)), "--n-frequencies": (1, ()), "--sigma": (1, ("1.5",)), "--width": (1, ()),
    "--depth": (1, ()), "--branch-depth": (1, ()), "--max-displacement": (1, ("0", "1.5")),
    "--views": (1, ()), "--view-sigma": (1, ("0", "1.5")), "--render-size": (1, ()),
    "--camera-distance": (1, ("1.5",)), "--background": (3, ("0",)), "--anchor": (2, ("-1", "0", "1.5")),
    "--augs": (1, ()), "--local-augs": (1, ("0",)), "--displ-augs": (1, ("0",)), "--crop-scale": (1, ()),
    "--displ-crop-scale": (1, ()), "--iterations": (1, ()), "--lr": (1, ("1.5",)), "--lr-decay": (1, ("1.5",)),
    "--lr-step": (1, ()), "--seed": (1, ("0",)), "--preview-size": (1, ()), "--turntable-frames": (1, ("0",)),
    "--turntable-size": (1, ()), "--texture": (1, ("0",)), "--eval-every": (1, ("0",)), "--preview-every": (1, ("0",)),
    "--elevation-band": (2, ("-1", "0", "1.5")),
}
ANCHOR = {"--views": (1, ()), "--elevation-band": (2, ("-1", "0", "1.5")), "--views-per-batch": (1, ()),
          "--smoothing": (1, ("0", "1.5")), "--max-faces": (1, ()), "--top": (1, ("0",))}
INFO = {"--max-faces": (1, ())}
VIEW = {"--size": (2, ()), "--frame": (1, ("0",)), "--web": (1, ())}
APPLY = {"--preview-size": (1, ()), "--max-faces": (1, ()), "--texture": (1, ("0",))}
BAKE = {"--texture": (1, ())}
EVALUATE = {"--its-threshold": (1, ("-1", "0"))}
MORPH = {"--steps": (1, ()), "--frame-size": (1, ())}
APP = {"--port": (1, ()), "--concurrency": (1, ()), "--queue-size": (1, ()), "--max-faces": (1, ()),
       "--keep-hours": (1, ("1.5",)), "--max-upload-mb": (1, ("1.5",))}
BLENDER_ADDON = {}
# a batch takes every stylize setting for its jobs and refuses a bad one before it starts anything
BATCH = {**STYLIZE, "--seeds": (1, ("0",)), "--cpus-per-job": (1, ("1.5",)), "--gpus-per-job": (1, ("0",))}
COMMANDS = (("stylize", STYLIZE), ("anchor", ANCHOR), ("info", INFO), ("view", VIEW), ("apply", APPLY),
            ("bake", BAKE), ("evaluate", EVALUATE), ("batch", BATCH), ("morph", MORPH), ("app", APP),
            ("blender-addon", BLENDER_ADDON))


def names(flag: str, line: str) -> bool:
    """Whether ``line`` names ``flag`` itself, not a longer flag it begins (--lr in --lr-decay)."""
    return re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", line) is not None


def test_names_matches_whole_flags_only():
    assert names("--lr", "error: --lr must be a positive number") and names("--lr", "argument --lr: expected")
    assert not names("--lr", "error: --lr-decay must be a positive number") and not names("--views", "--views-per-batch")


def _cases():
    for command, flags in COMMANDS:
        for flag, (count, accepted) in flags.items():
            for value in BAD_VALUES:
                if value not in accepted:
                    yield pytest.param(command, flag, [value] * count, id=f"{command}{flag}={value}")


def test_the_tables_cover_every_numeric_flag():
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices
    assert {name for name, _ in COMMANDS} == set(sub)
    for command, table in COMMANDS:
        numeric = {action.option_strings[-1] for action in sub[command]._actions
                   if action.option_strings and action.type in (int, float) or
                   (action.option_strings and getattr(action.type, "__name__", "") in ("positive_int", "tcp_port", "texture_size", "cosine",
                                                                            "positive_float"))}
        assert numeric == set(table), command


@pytest.mark.parametrize("command, flag, values", list(_cases()))
def test_bad_number_is_one_line_and_nothing_is_written(tmp_path, monkeypatch, capsys, command, flag, values):
    mesh = tmp_path / "mesh.obj"
    save_mesh(mesh_from_arrays(*procedural.icosphere(1)), mesh)
    (tmp_path / "prompts.txt").write_text("a red sphere\n")
    monkeypatch.chdir(tmp_path)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    argv = {"stylize": ["stylize", str(mesh), "a red sphere", "--encoder", "demo", "--out", str(tmp_path / "out")],
            "anchor": ["anchor", str(mesh), "a red sphere", "--encoder", "demo"],
            "info": ["info", str(mesh)],
            "view": ["view", str(mesh), "--screenshot", str(tmp_path / "shot.png")],
            "apply": ["apply", str(tmp_path / "run"), str(mesh), "--out", str(tmp_path / "out")],
            "bake": ["bake", str(tmp_path / "run")],
            "evaluate": ["evaluate", str(tmp_path / "run"), "--encoder", "demo"],
            "morph": ["morph", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "out")],
            "app": ["app", "--data-dir", str(tmp_path / "data")],
            "batch": ["batch", "--from-folder", str(tmp_path), "--prompts", str(tmp_path / "prompts.txt"), "--encoder",
                      "demo", "--out", str(tmp_path / "out")]}[command]
    try:
        status = cli.main([*argv, flag, *values])
    except SystemExit as exit_:  # argparse's own type errors
        status = exit_.code
    err = capsys.readouterr().err
    assert status != 0
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and names(flag, lines[0]), err
    assert "Traceback" not in err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


@pytest.mark.parametrize("command, flag, path", [
    ("anchor", "--sheet", "/proc/sheet.png"), ("anchor", "--score-map", "/proc/map.ply"),
    ("view", "--screenshot", "/proc/shot.png"), ("stylize", "--out", "/proc/run"),
    ("anchor", "--sheet", "{tmp}/file/sheet.png"), ("view", "--screenshot", "{tmp}/file/shot.png"),
])
def test_unwritable_output_path_is_one_line_before_any_work(tmp_path, monkeypatch, capsys, command, flag, path):
    mesh = tmp_path / "mesh.obj"
    save_mesh(mesh_from_arrays(*procedural.icosphere(1)), mesh)
    (tmp_path / "file").write_text("a file where a folder should be")
    monkeypatch.chdir(tmp_path)
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    argv = {"anchor": ["anchor", str(mesh), "a red sphere", "--encoder", "demo"],
            "view": ["view", str(mesh)],
            "stylize": ["stylize", str(mesh), "a red sphere", "--encoder", "demo", "--anchor", "0", "0"]}[command]
    status = cli.main([*argv, flag, path.format(tmp=tmp_path)])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert status == 1 and len(lines) == 1 and names(flag, lines[0]) and "Traceback" not in err, err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


class _Reached(Exception):
    """Raised where a command's work would begin: every check of its settings has passed."""


# where each command's checks end and its work begins (patched to raise _Reached)
WORK_BEGINS = {"stylize": "text2mesh.pipeline.stylize._run", "batch": "text2mesh.pipeline.batch.driver._run_on_ray",
               "anchor": "text2mesh.pipeline.anchor.command.search_anchor"}


def _accepted():
    for command, flags in COMMANDS:
        for flag, (count, accepted) in flags.items():
            for value in accepted:
                yield pytest.param(command, flag, [value] * count, id=f"{command}{flag}={value}")


@pytest.mark.parametrize("command, flag, values", list(_accepted()))
def test_the_values_listed_as_accepted_are_accepted(tmp_path, monkeypatch, capsys, command, flag, values):
    """The tables above claim these values are fine: the parser takes them, and where a command checks its
    settings before working (stylize, batch, anchor), every check passes and the work is reached."""
    mesh = tmp_path / "mesh.obj"
    save_mesh(mesh_from_arrays(*procedural.icosphere(1)), mesh)
    (tmp_path / "prompts.txt").write_text("a red sphere\n")
    monkeypatch.chdir(tmp_path)
    anchor = [] if flag == "--anchor" else ["--anchor", "0", "0"]
    argv = {"stylize": ["stylize", str(mesh), "a red sphere", "--encoder", "demo", "--out", str(tmp_path / "out"),
                        *anchor],
            "anchor": ["anchor", str(mesh), "a red sphere", "--encoder", "demo"],
            "view": ["view", str(mesh)],
            "apply": ["apply", str(tmp_path / "run"), str(mesh), "--out", str(tmp_path / "out")],
            "evaluate": ["evaluate", str(tmp_path / "run"), "--encoder", "demo"],
            "app": ["app", "--data-dir", str(tmp_path / "data")],
            "batch": ["batch", "--from-folder", str(tmp_path), "--prompts", str(tmp_path / "prompts.txt"), "--encoder",
                      "demo", "--out", str(tmp_path / "out"), *anchor]}[command]
    arguments = cli.build_parser().parse_args([*argv, flag, *values])  # argparse's own types take it
    assert getattr(arguments, flag[2:].replace("-", "_")) is not None
    if command not in WORK_BEGINS:
        return
    reached = []

    def work(*args, **kwargs):
        reached.append(True)
        raise _Reached

    monkeypatch.setattr(WORK_BEGINS[command], work)
    with pytest.raises(_Reached):
        cli.main([*argv, flag, *values])
    assert reached and "error" not in capsys.readouterr().err
