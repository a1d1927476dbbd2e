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


def test_a_bad_flag_value_is_refused_before_torch_and_the_encoders_are_imported(tmp_path):
    """`stylize ... --iterations -5` said no after 6-7 s of imports (anchor and bake likewise); now as soon as
    --help would answer."""
    (tmp_path / "jobs.csv").write_text("mesh,prompt\nm.obj,a red vase\n")
    cases = [
        (["stylize", "m.obj", "a red vase", "--iterations", "-5"], "--iterations must be a positive integer, got -5"),
        (["stylize", "--resume", "somewhere", "--lr", "nan"], "--lr must be a positive number, got nan"),
        (["stylize", "m.obj", "p", "--precision", "bf16", "--views", "0"], "--views must be a positive integer"),
        (["batch", "jobs.csv", "--out", "o", "--crop-scale", "2"], "--crop-scale must be a fraction"),
        (["anchor", "m.obj", "a red vase", "--views", "0"], "--views must be a positive number of candidate views"),
        (["anchor", "m.obj", "a red vase", "--top", "-1"], "--top must be >= 0, got -1"),
        (["bake", "run", "--texture", "0"], "--texture 0 bakes nothing"),
    ]
    code = (f"import sys; sys.path.insert(0, {str(ROOT)!r}); import cli\n"
            f"for argv in {[argv for argv, _ in cases]!r}:\n"
            "    print(cli.main(argv), flush=True)\n"
            f"print(sorted(m for m in {HEAVY + ('text2mesh.encoders.clip',)!r} if m in sys.modules))\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.stdout.splitlines() == ["1"] * len(cases) + ["[]"], done.stderr
    errors = done.stderr.splitlines()
    assert len(errors) == len(cases) and all(message in line for line, (_, message) in zip(errors, cases))
    assert all(line.startswith("error: ") for line in errors) and not (tmp_path / "o").exists()


def test_flags_are_not_matched_by_their_prefix():
    """--iteration 20 was silently --iterations 20; a typo is an error on every parser."""
    done = subprocess.run([sys.executable, "cli.py", "stylize", "m.obj", "p", "--iteration", "20"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.splitlines() == ["error: unrecognized arguments: --iteration 20 (see python cli.py --help)"]
    parser = cli.build_parser()
    commands = [a for a in parser._actions if a.dest == "command"][0].choices
    assert parser.allow_abbrev is False and all(sub.allow_abbrev is False for sub in commands.values())
