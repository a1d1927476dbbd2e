"""Batch overhead: N short stylize jobs through `cli.py batch` against the same jobs run one after another.

    python bench/batch.py [--jobs 8] [--iterations 40] [--threads 1]

``sequential_s`` runs ``cli.py stylize`` once per job (each process imports the package and loads
the encoder); ``batch_s`` is one ``cli.py batch`` over the same jobs on a local Ray instance with
``--cpus-per-job THREADS`` (so as many jobs at once as the machine has cores / THREADS), Ray's
start and stop included; ``rerun_s`` is the same batch command again, every job already done.
Both use the demo encoder, the procedural vase of ``make demo``, no texture and no turntable, and
THREADS torch threads per job. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROMPTS = ("a red vase", "a blue vase", "a vase made of wicker", "a blue and yellow striped vase")


def timed(command: list[str], env: dict) -> float:
    start = time.perf_counter()
    subprocess.run(command, cwd=ROOT, env=env, check=True, capture_output=True)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=8)
    parser.add_argument("--iterations", type=int, default=40)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    env = {**os.environ, "OMP_NUM_THREADS": str(args.threads)}
    settings = ["--encoder", "demo", "--anchor", "90", "15", "--iterations", str(args.iterations),
                "--turntable-frames", "0", "--texture", "0"]
    jobs = [(PROMPTS[k % len(PROMPTS)], k // len(PROMPTS)) for k in range(args.jobs)]
    mesh = ROOT / "examples" / "vase.obj"
    cli = [sys.executable, str(ROOT / "cli.py")]
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        sequential = sum(timed([*cli, "stylize", str(mesh), prompt, "--seed", str(seed), *settings, "--no-progress",
                                "--out", str(folder / "sequential" / str(k))], env)
                         for k, (prompt, seed) in enumerate(jobs))
        jobs_file = folder / "jobs.jsonl"
        jobs_file.write_text("".join(json.dumps({"mesh": str(mesh), "prompt": p, "seed": s}) + "\n" for p, s in jobs))
        batch = [*cli, "batch", str(jobs_file), "--out", str(folder / "batch"), "--cpus-per-job", str(args.threads),
                 *settings]
        batch_s = timed(batch, env)
        rerun_s = timed(batch, env)
    print(json.dumps({
        "jobs": args.jobs, "iterations": args.iterations, "threads_per_job": args.threads,
        "cores": os.cpu_count(), "cpu": platform.processor() or platform.machine(),
        "sequential_s": round(sequential, 1), "batch_s": round(batch_s, 1), "rerun_s": round(rerun_s, 1),
        "speedup": round(sequential / batch_s, 2),
    }))


if __name__ == "__main__":
    main()
