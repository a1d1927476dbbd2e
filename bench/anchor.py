"""Benchmark of the anchor-view search: N candidate views of a ~50k-face mesh, ONNX-scored.

Prints one JSON object: the search's wall time with the scorer open (renders + scoring), the same
with the int8-quantized image tower, a cold search that opens the scorer itself, the one-off ONNX
export (cached on disk per weights), and the render and scoring parts measured alone.
Random weights are fine: the cost of a forward pass does not depend on their values.

    python bench/anchor.py [--views 64] [--faces 50000] [--model ViT-B-32] [--repeats 2]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TARGET_SECONDS = 15.0


def _sphere_with_faces(faces: int):
    """A UV sphere with about ``faces`` triangles (2 per grid cell plus the pole fans)."""
    from text2mesh.io import mesh_from_arrays, procedural

    segments = max(8, round(math.sqrt(faces)))
    rings = max(3, round(faces / (2 * segments)) + 1)
    return mesh_from_arrays(*procedural.uv_sphere(rings=rings, segments=segments), frame="sphere")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=64)
    parser.add_argument("--faces", type=int, default=50_000)
    parser.add_argument("--model", default="ViT-B-32")
    parser.add_argument("--repeats", type=int, default=2, help="timed searches; the best is reported")
    parser.add_argument("--cache", default=None, help="ONNX export cache (default: a temporary folder)")
    args = parser.parse_args()

    import numpy as np
    import torch

    from text2mesh.encoders import load_encoder, onnx_scorer_for
    from text2mesh.pipeline.anchor.search import AnchorConfig, candidate_cameras, candidate_views, search_anchor
    from text2mesh.pipeline.render.raycast import raycast_render

    cache = Path(args.cache) if args.cache else Path(tempfile.mkdtemp(prefix="t2m-bench-"))
    os.environ["TEXT2MESH_CACHE"] = str(cache)
    mesh = _sphere_with_faces(args.faces)
    torch.manual_seed(0)  # the same random weights every run, so a --cache export is reused
    encoder = load_encoder(args.model, pretrained=None)
    config = AnchorConfig(n_views=args.views)
    prompt = "a bumpy red and white striped sphere"

    start = time.perf_counter()
    scorer = onnx_scorer_for(encoder)
    export_s = time.perf_counter() - start

    def timed(function, repeats):
        times, value = [], None
        for _ in range(repeats):
            start = time.perf_counter()
            value = function()
            times.append(time.perf_counter() - start)
        return min(times), times, value

    cold_s, _, _ = timed(lambda: search_anchor(mesh, prompt, encoder, config), 1)
    warm_s, warm_all, result = timed(lambda: search_anchor(mesh, prompt, encoder, config, scorer=scorer), args.repeats)
    quantized = onnx_scorer_for(encoder, quantized=True)
    int8_s, int8_all, _ = timed(
        lambda: search_anchor(mesh, prompt, encoder, config, scorer=quantized), args.repeats)

    azimuth, elevation = candidate_views(config.n_views, config.elevation_band)
    start = time.perf_counter()
    renders = raycast_render(mesh.vertices, mesh.faces, candidate_cameras(azimuth, elevation), encoder.image_size)
    render_s = time.perf_counter() - start
    images = renders.image.permute(0, 3, 1, 2).contiguous().numpy()
    start = time.perf_counter()
    scorer.score(images, [prompt])
    score_s = time.perf_counter() - start

    print(json.dumps({
        "benchmark": "anchor_search",
        "model": args.model,
        "weights": "random initialization",
        "views": config.n_views,
        "faces": int(len(mesh.faces)),
        "image_size": encoder.image_size,
        "views_per_batch": config.views_per_batch,
        "torch_threads": torch.get_num_threads(),
        "cpu_count": os.cpu_count(),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "onnx_export_s": round(export_s, 3),
        "search_s": round(warm_s, 3),
        "search_s_all": [round(t, 3) for t in warm_all],
        "search_cold_s": round(cold_s, 3),
        "search_int8_s": round(int8_s, 3),
        "search_int8_s_all": [round(t, 3) for t in int8_all],
        "render_all_views_s": round(render_s, 3),
        "score_all_views_s": round(score_s, 3),
        "per_view_ms": round(1000 * warm_s / config.n_views, 1),
        "target_s": TARGET_SECONDS,
        "within_target": bool(warm_s < TARGET_SECONDS),
        "best_view": {"azimuth": round(result.azimuth, 2), "elevation": round(result.elevation, 2)},
        "rendered_coverage": round(float(np.mean(renders.mask.numpy())), 4),
    }))


if __name__ == "__main__":
    main()
