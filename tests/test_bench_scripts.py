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
