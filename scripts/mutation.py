"""Mutation testing's bookkeeping over mutmut's results (``make mutate``, ``make mutate-sample``).

    python scripts/mutation.py sample [--per-module N] [--seed S] [--modules PATH ...]   names of N mutants of each module
    python scripts/mutation.py report [--json] [--names FILE]       kill rate per module, survivors

mutmut keeps one ``mutants/<module path>.meta`` per mutated module: every mutant's name and the
exit status of its tests (1 killed, 0 survived, 33 no test reaches it, None not run yet). The
kill rate is killed / (killed + survived + timeouts counted as killed) over the mutants that ran.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
from pathlib import Path

MUTANTS = Path(__file__).resolve().parents[1] / "mutants"


def _status(code) -> str:
    """mutmut's own name for an exit status ("killed", "survived", "no tests", "timeout", ...)."""
    from mutmut.stats import status_by_exit_code  # deferred: installed by make mutate

    return "not run" if code is None else status_by_exit_code[code]


def _results() -> dict[str, dict[str, int | None]]:
    """Module -> mutant name -> exit status, from mutmut's .meta files."""
    found = {}
    for meta in sorted(MUTANTS.rglob("*.py.meta")):
        module = str(meta.relative_to(MUTANTS))[: -len(".meta")]
        found[module] = json.loads(meta.read_text())["exit_code_by_key"]
    if not found:
        sys.exit("no mutmut results in mutants/: run make mutate (or make mutate-sample) first")
    return found


def sample(per_module: int, seed: int, modules: list[str] | None = None) -> list[str]:
    """Names of ``per_module`` mutants of each module (of ``modules`` only, when given), drawn with ``seed``."""
    chooser = random.Random(seed)
    names = []
    for module, statuses in _results().items():
        if modules and module not in modules:
            continue
        keys = sorted(statuses)
        names += sorted(chooser.sample(keys, min(per_module, len(keys))))
    return names


def report(names: set[str] | None) -> dict:
    modules = {}
    for module, statuses in _results().items():
        chosen = {k: v for k, v in statuses.items() if names is None or k in names}
        counts: dict[str, int] = {}
        for status in chosen.values():
            label = _status(status)
            counts[label] = counts.get(label, 0) + 1
        killed = counts.get("killed", 0) + counts.get("timeout", 0)
        ran = killed + counts.get("survived", 0)
        modules[module] = {"mutants": len(chosen), **counts, "kill_rate": round(killed / ran, 3) if ran else None,
                           "survivors": sorted(k for k, v in chosen.items() if v == 0)}
    return modules


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    sampling = commands.add_parser("sample", help="print a seeded sample of mutant names, one per line")
    sampling.add_argument("--per-module", type=int, default=40)
    sampling.add_argument("--seed", type=int, default=0)
    sampling.add_argument("--modules", nargs="+", metavar="PATH",
                          help="sample only these modules (as setup.cfg names them, e.g. text2mesh/pipeline/stylize.py)")
    reporting = commands.add_parser("report", help="kill rate per module and the surviving mutants")
    reporting.add_argument("--json", action="store_true", help="print JSON instead of a table")
    reporting.add_argument("--names", type=Path, help="only the mutants named in this file (a sample)")
    args = parser.parse_args(argv)
    if args.command == "sample":
        print("\n".join(sample(args.per_module, args.seed, args.modules)))
        return 0
    names = set(args.names.read_text().split()) if args.names else None
    modules = report(names)
    if args.json:
        print(json.dumps(modules, indent=1))
        return 0
    for module, row in modules.items():
        rate = "n/a" if row["kill_rate"] is None else f"{100 * row['kill_rate']:.0f}%"
        print(f"{module:40s} {row['mutants']:4d} mutants  killed {row.get('killed', 0):4d}  survived "
              f"{row.get('survived', 0):4d}  no tests {row.get('no tests', 0):4d}  not run {row.get('not run', 0):4d}"
              f"  kill rate {rate}")
    for module, row in modules.items():
        for name in row["survivors"]:
            print(f"survived: {name}  (mutmut show {name})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
