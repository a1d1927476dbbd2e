import subprocess
import sys

import cli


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
