"""Benchmark of the CLIP encoder: training-step cost, torch vs ONNX vs int8 view scoring, offline failure.

Prints one JSON object:

- ``fwd_bwd_frozen_s`` / ``fwd_bwd_unfrozen_s``: forward + backward of ``--images`` renders at the
  encoder's input size (the paper's 5 views x 3 loss terms = 15), gradients w.r.t. the images only
  (weights frozen, as training uses it) vs. weight gradients too;
- ``score64_torch_s`` / ``score64_onnx_s`` / ``score64_int8_s``: cosine scores of ``--views`` views
  against one prompt, torch without autograd vs. onnxruntime float32 vs. int8 image tower;
- ``int8_top1_agreement``: how often int8 picks the float32 scorer's best view, over random
  batches of 8 smooth random views; ``int8_max_score_diff``: the largest score difference;
- ``onnx_max_abs_diff_image`` / ``_text``: float32 ONNX vs torch embeddings (8 views, 3 prompts);
- ``onnx_export_s`` / ``int8_quantize_s``: the one-off costs that the on-disk cache saves;
- ``offline_error_s``: wall time of a fresh process that asks for absent weights with the network
  refused, imports included, until its one-line error;
- ``peak_mib``: the process's peak resident memory (and ``cuda_peak_mib`` on CUDA).

Random weights are fine: the cost of a forward pass does not depend on their values.

    python bench/encoder.py [--model ViT-B-32] [--images 15] [--views 64] [--repeats 2] [--device cpu]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

_OFFLINE_SCRIPT = textwrap.dedent("""
    import socket, sys
    def refuse(*args, **kwargs):
        raise OSError("network unreachable")
    socket.create_connection = refuse
    socket.socket.connect = refuse
    from text2mesh.encoders import load_encoder
    from text2mesh.errors import Text2MeshError
    try:
        load_encoder("ViT-B-32", "openai")
    except Text2MeshError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(1)
    sys.exit(0)
""")


def _best_of(repeats: int, function) -> float:
    """Minimum wall time over ``repeats`` calls, after one warm-up call."""
    function()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def _offline_error_seconds(root: Path) -> float:
    environment = {k: v for k, v in os.environ.items() if not k.endswith("_OFFLINE")}
    environment.update(HOME=str(root / "home"), TEXT2MESH_WEIGHTS=str(root / "weights"),
                       HF_HOME=str(root / "hf"), PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    start = time.perf_counter()
    result = subprocess.run([sys.executable, "-c", _OFFLINE_SCRIPT], env=environment, capture_output=True,
                            text=True, timeout=120)
    elapsed = time.perf_counter() - start
    if result.returncode != 1 or not result.stderr.startswith("error: CLIP weights for ViT-B-32"):
        raise SystemExit(f"offline check misbehaved (exit {result.returncode}): {result.stderr.strip()[:300]}")
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="ViT-B-32", help="open_clip model name (random weights)")
    parser.add_argument("--images", type=int, default=15, help="renders per training step")
    parser.add_argument("--views", type=int, default=64, help="views scored by the anchor search")
    parser.add_argument("--repeats", type=int, default=2, help="timed repetitions after a warm-up")
    parser.add_argument("--agreement-batches", type=int, default=20, help="random view batches for int8 agreement")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()

    import numpy as np
    import torch
    import torch.nn.functional as F

    from text2mesh.encoders import OnnxScorer, load_encoder, onnx_scorer_for

    torch.manual_seed(0)
    encoder = load_encoder(args.model, pretrained=None, device=args.device)
    size = encoder.image_size
    prompt = ["a vase made of wicker"]
    target = encoder.encode_text(prompt)
    renders = torch.rand(args.images, 3, size, size, device=encoder.device)

    def training_step() -> None:
        images = renders.clone().requires_grad_(True)
        loss = -F.cosine_similarity(encoder.encode_image(images).mean(0, keepdim=True), target).sum()
        loss.backward()
        if encoder.device.type == "cuda":
            torch.cuda.synchronize()

    frozen = _best_of(args.repeats, training_step)
    encoder.model.requires_grad_(True)
    unfrozen = _best_of(args.repeats, training_step)
    encoder.model.requires_grad_(False)
    encoder.model.zero_grad(set_to_none=True)

    views = torch.rand(args.views, 3, size, size, generator=torch.Generator().manual_seed(1))

    def torch_scores() -> None:
        with torch.no_grad():
            F.cosine_similarity(encoder.encode_image(views.to(encoder.device))[:, None], target[None], dim=-1).cpu()

    score_torch = _best_of(args.repeats, torch_scores)

    with tempfile.TemporaryDirectory(prefix="text2mesh-bench-") as scratch:
        scratch = Path(scratch)
        start = time.perf_counter()
        scorer = onnx_scorer_for(encoder, scratch / "cache")
        export_s = time.perf_counter() - start
        score_onnx = _best_of(args.repeats, lambda: scorer.score(views, prompt))
        with torch.no_grad():
            torch_views = encoder.encode_image(views[:8].to(encoder.device)).cpu().numpy()
        onnx_image_diff = float(np.abs(scorer.image_embeddings(views[:8]) - torch_views).max())
        prompts = prompt + ["a red sphere", "a bumpy stone statue of a horse"]
        onnx_text_diff = float(np.abs(scorer.text_embeddings(prompts) - encoder.encode_text(prompts).cpu().numpy()).max())
        start = time.perf_counter()
        quantized = OnnxScorer(scorer.directory, quantized=True)
        quantize_s = time.perf_counter() - start
        score_int8 = _best_of(args.repeats, lambda: quantized.score(views, prompt))

        generator = torch.Generator().manual_seed(2)
        agree, max_diff = 0, 0.0
        for _ in range(args.agreement_batches):
            batch = F.interpolate(torch.rand(8, 3, 4, 4, generator=generator), size=size, mode="bilinear",
                                  align_corners=False)
            full, low = scorer.score(batch, prompt)[:, 0], quantized.score(batch, prompt)[:, 0]
            agree += int(np.argmax(full) == np.argmax(low))
            max_diff = max(max_diff, float(np.abs(full - low).max()))
        offline_s = _offline_error_seconds(scratch)

    result = {
        "model": args.model,
        "device": str(encoder.device),
        "torch_threads": torch.get_num_threads(),
        "images": args.images,
        "image_size": size,
        "fwd_bwd_frozen_s": round(frozen, 3),
        "fwd_bwd_unfrozen_s": round(unfrozen, 3),
        "views": args.views,
        "score64_torch_s": round(score_torch, 3),
        "score64_onnx_s": round(score_onnx, 3),
        "score64_int8_s": round(score_int8, 3),
        "int8_top1_agreement": round(agree / args.agreement_batches, 3),
        "int8_max_score_diff": round(max_diff, 4),
        "onnx_max_abs_diff_image": float(f"{onnx_image_diff:.2e}"),
        "onnx_max_abs_diff_text": float(f"{onnx_text_diff:.2e}"),
        "onnx_export_s": round(export_s, 2),
        "int8_quantize_s": round(quantize_s, 2),
        "onnx_providers": scorer.providers,
        "offline_error_s": round(offline_s, 2),
        "peak_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
    }
    if encoder.device.type == "cuda":
        result["cuda_peak_mib"] = round(torch.cuda.max_memory_allocated() / 2**20, 1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
