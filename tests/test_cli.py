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
