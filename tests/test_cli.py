import subprocess
import sys
from pathlib import Path

import cli

ROOT = Path(__file__).resolve().parents[1]


def test_help_lists_subcommands(capsys):
    try:
        cli.main(["--help"])
    except SystemExit as exit_:
        assert exit_.code == 0
    out = capsys.readouterr().out
    for name in ("info", "anchor", "stylize", "view"):
        assert name in out


def test_unknown_subcommand_exits_nonzero():
    result = subprocess.run([sys.executable, "cli.py", "frobnicate"], capture_output=True, text=True)
    assert result.returncode != 0
    assert "Traceback" not in result.stderr


def test_every_subcommand_help_prints_and_no_flag_help_says_what_the_flag_does(capsys):
    import pytest

    for name in ("info", "anchor", "stylize", "view"):
        with pytest.raises(SystemExit) as exit_:
            cli.main([name, "--help"])
        assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "every 5% otherwise" in out  # a literal percent sign survives argparse's formatting
    # a --no-X flag's help describes what the flag does, not the default it turns off
    assert "Feed the raw positions to the MLP instead of random Fourier features" in " ".join(out.split())


HEAVY = ("torch", "open3d", "trimesh", "scipy", "onnxruntime", "open_clip", "ray", "matplotlib", "xatlas")


def test_help_and_argument_errors_import_no_heavy_library():
    """--help of every subcommand, and a refused flag, stay fast: no heavy library is imported (0.2 s
    on a 2-core machine, against 3.3 s when the batch's job table imported torch)."""
    code = (
        "import sys, cli\n"
        "parser = cli.build_parser()\n"
        "commands = [a for a in parser._actions if a.dest == 'command'][0].choices\n"
        "for argv in [['--help']] + [[c, '--help'] for c in commands] + [['stylize', 'm.obj', '--iterations', 'x']]:\n"
        "    try:\n"
        "        parser.parse_args(argv)\n"
        "    except SystemExit:\n"
        "        pass\n"
        f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "[]"
