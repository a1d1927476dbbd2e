#!/usr/bin/env bash
# The CUDA checks and benchmarks in one run (under 8 minutes on one GPU): the CUDA-marked tests,
# then the render, encoder and iteration benchmarks on CUDA, each printing its JSON lines.
#
#     bash bench/gpu.sh            # with the project's .venv (make setup)
#     PYTHON=python bash bench/gpu.sh
#
# Each step has its own time limit so that one slow step cannot eat the others' time; the exit
# status is the number of steps that failed.
set -u
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-.venv/bin/python}
failed=0

step() {  # step SECONDS NAME COMMAND...
    local limit=$1 name=$2
    shift 2
    echo "== $name" >&2
    local start=$SECONDS
    timeout "$limit" "$@" || { echo "== $name failed (exit $?)" >&2; failed=$((failed + 1)); }
    echo "== $name took $((SECONDS - start)) s" >&2
}

"$PYTHON" - <<'PY' || { echo "no CUDA device visible to torch; nothing to measure" >&2; exit 1; }
import json, sys, torch
if not torch.cuda.is_available():
    sys.exit(1)
print(json.dumps({"device": torch.cuda.get_device_name(0), "torch": torch.__version__, "cuda": torch.version.cuda}))
PY
step 150 "CUDA-marked tests" "$PYTHON" -m pytest -m cuda -p no:cacheprovider -q --durations=5
step 90 "render benchmark (CUDA)" "$PYTHON" bench/render.py --device cuda --repeats 10
step 90 "encoder benchmark (CUDA)" "$PYTHON" bench/encoder.py --device cuda --repeats 5
step 180 "iteration benchmark (CUDA)" "$PYTHON" bench/iteration.py --device cuda --iterations 10 --encoders ViT-B-32 demo --precision fp32 fp16 bf16
exit "$failed"
