"""The benchmark scripts start: the CUDA script says plainly when there is no GPU (it then measures nothing)."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(torch.cuda.is_available(), reason="on a GPU machine bench/gpu.sh measures for minutes")
def test_gpu_script_refuses_a_machine_without_cuda():
    done = subprocess.run(["bash", str(ROOT / "bench" / "gpu.sh")], cwd=ROOT, capture_output=True, text=True,
                          timeout=120, env={"PYTHON": sys.executable, "PATH": "/usr/bin:/bin"})
    assert done.returncode == 1
    assert done.stderr.strip().splitlines()[-1] == "no CUDA device visible to torch; nothing to measure"
    assert "== CUDA-marked tests" not in done.stderr  # nothing ran


def test_the_preview_benchmark_prints_its_measures():
    import json

    done = subprocess.run([sys.executable, "bench/preview.py", "--faces", "2000", "--repeats", "1"], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    (row,) = [json.loads(line) for line in done.stdout.splitlines()]
    assert row["faces"] >= 1900 and row["preview_s"] > 0 and row["iteration_s"] > 0
    assert row["default_interval"] == 30 and row["share_at_default"] == pytest.approx(
        row["preview_s"] / (30 * row["iteration_s"]), rel=0.1)


def test_the_command_line_benchmark_times_a_refusal_made_before_torch():
    import json

    done = subprocess.run([sys.executable, "bench/cli.py", "--repeats", "1"], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    row = json.loads(done.stdout)
    assert row["torch_imported"] is False and row["help_s"] > 0 and row["refusal_s"] > 0
    assert row["ratio"] == pytest.approx(row["refusal_s"] / row["help_s"], rel=0.05)


def test_the_iteration_benchmark_reports_what_the_loop_adds_and_the_profile():
    import json

    done = subprocess.run([sys.executable, "bench/iteration.py", "--faces", "2000", "--iterations", "1",
                           "--encoders", "demo", "--threads", "1", "--profile", "4"], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    (row,) = [json.loads(line) for line in done.stdout.splitlines()]
    assert row["ratio"] == pytest.approx(row["iteration_s"] / row["encoder_fwd_bwd_s"], rel=1e-3)
    assert set(row["outside_encoder"]) == {"field_s", "renders_s", "augment_s"}
    assert all(seconds > 0 for seconds in row["outside_encoder"].values())
    shown = row["profile"]
    assert len(shown) == 4 and all(op["op"].startswith("aten::") or "::" in op["op"] for op in shown)
    assert [op["self_s"] for op in shown] == sorted((op["self_s"] for op in shown), reverse=True)
