"""How long the command line takes to say no: a refused flag value against --help.

    python bench/cli.py [--repeats 5]

Prints one JSON object:
    help_s          median wall time of ``cli.py --help`` in a fresh process
    refusal_s       median wall time of ``cli.py stylize MESH PROMPT --iterations -5`` (refused, exit 1)
    ratio           refusal_s / help_s: near 1 while the refusal comes before torch and the encoders are
                    imported (it was 6-7 s, about 30x, when the settings were checked after them)
    torch_imported  whether the refused run imported torch (it must not)
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Runs cli.main in the child and reports whether torch got imported, so the measure proves what it times.
_CHILD = "import sys; sys.argv[0] = 'cli.py'; import cli; code = cli.main(sys.argv[1:]); print('torch' in sys.modules)"


def _timed(argv: list[str], cwd: str) -> tuple[float, subprocess.CompletedProcess]:
    began = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", _CHILD, *argv], cwd=cwd, capture_output=True, text=True,
                          env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}, timeout=300)
    return time.perf_counter() - began, done


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="fresh processes per command (default: 5)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        (Path(folder) / "mesh.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
        helps, refusals, imported = [], [], False
        for _ in range(args.repeats):
            seconds, _done = _timed(["--help"], folder)  # argparse exits 0 after printing
            helps.append(seconds)
            seconds, done = _timed(["stylize", "mesh.obj", "a red vase", "--iterations", "-5"], folder)
            if "--iterations must be a positive integer" not in done.stderr:
                raise SystemExit(f"the refusal did not happen: {done.stderr.strip()}")
            refusals.append(seconds)
            imported |= done.stdout.strip().endswith("True")
    help_s, refusal_s = statistics.median(helps), statistics.median(refusals)
    print(json.dumps({"help_s": round(help_s, 3), "refusal_s": round(refusal_s, 3),
                      "ratio": round(refusal_s / help_s, 2), "torch_imported": imported}))


if __name__ == "__main__":
    main()
