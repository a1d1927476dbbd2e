"""Decides the light model of ``--material pbr`` training by measurement; prints one JSON object.

    python bench/material.py [--steps 300] [--size 64] [--views 6] [--seed 0] [--threads 1]

A sphere of one known material (base colour (0.7, 0.3, 0.2) sRGB, roughness 0.35, metallic 0.8)
is rendered from ``--views`` cameras around and above/below it; free per-vertex base colour,
roughness and metallic (sigmoids of logits, from base 0.5, roughness 0.7, metallic 0.02) are
fitted to those images by image MSE with Adam. Variants:

* ``fixed``: every step sees the studio rig (:func:`studio_rig`) only;
* ``turned``: every step draws a turned rig (:func:`turned_rig`) and renders the target under it;
* ``learnt``: the studio rig's images, but the rig's directions, colours and ambient are fitted too
  (a light the model could explain the shading with instead of the base colour).

Reported per variant: ``base_std``, the standard deviation over vertices of the recovered base
colour (mean of the three channels; 0 for a perfect fit of a uniform material: shading baked into
the base shows up here), ``base_error`` (mean absolute error), ``roughness_error`` and
``metallic_error`` (mean absolute error over vertices), and ``relit_rmse``, the image RMSE of the
recovered material against the truth under 4 held-out turned rigs (what a user relighting the mesh
sees). Vertices no view sees are excluded.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

TRUE_BASE, TRUE_ROUGHNESS, TRUE_METALLIC = (0.7, 0.3, 0.2), 0.35, 0.8


def _logit(p: float) -> float:
    return math.log(p / (1 - p))


def fit(variant: str, steps: int, size: int, views: int, seed: int) -> dict:
    import torch

    from text2mesh.io.procedural import uv_sphere
    from text2mesh.pipeline.render.cameras import look_at_cameras
    from text2mesh.pipeline.render.lights import LightRig, studio_rig, turned_rig
    from text2mesh.pipeline.render.rasterizer import rasterize
    from text2mesh.pipeline.render.shading import Material, shade

    vertices, faces = (torch.tensor(a) for a in uv_sphere(rings=16, segments=32))
    count = len(vertices)
    azimuths = torch.arange(views) * (2 * math.pi / views)
    elevations = torch.tensor([0.5 if i % 2 else -0.4 for i in range(views)])
    cameras = look_at_cameras(azimuths, elevations)
    fragments = rasterize(vertices, faces, cameras, size)  # fixed geometry: rasterize once
    true = (torch.tensor(TRUE_BASE).expand(count, 3), torch.full((count,), TRUE_ROUGHNESS),
            torch.full((count,), TRUE_METALLIC))

    def image(base, roughness, metallic, rig):
        return shade(fragments, vertices, faces, cameras, base, smooth_normals=True,
                     material=Material(roughness, metallic), lights=rig).image

    torch.manual_seed(seed)
    logits = [torch.zeros(count, 3), torch.full((count,), _logit(0.7)), torch.full((count,), _logit(0.02))]
    logits = [x.requires_grad_() for x in logits]
    parameters = list(logits)
    studio = studio_rig()
    if variant == "learnt":
        light_directions = studio.directions.clone().requires_grad_()
        light_log_colors = studio.colors.log().requires_grad_()
        light_log_ambient = studio.ambient.log().requires_grad_()
        parameters += [light_directions, light_log_colors, light_log_ambient]
    optimizer = torch.optim.Adam(parameters, lr=0.05)
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        studio_target = image(*true, studio)
    start = time.perf_counter()
    for _ in range(steps):
        optimizer.zero_grad()
        if variant == "turned":
            rig = turned_rig(studio, generator)
            with torch.no_grad():
                target = image(*true, rig)
        elif variant == "learnt":
            rig = LightRig(light_directions, light_log_colors.exp(), light_log_ambient.exp())
            target = studio_target
        else:
            rig, target = studio, studio_target
        loss = ((image(*(x.sigmoid() for x in logits), rig) - target) ** 2).mean()
        loss.backward()
        optimizer.step()
    seconds = time.perf_counter() - start
    base, roughness, metallic = (x.detach().sigmoid() for x in logits)
    seen = torch.zeros(count, dtype=torch.bool)
    seen[faces[fragments.face_ids[fragments.mask]].reshape(-1)] = True
    held_out = torch.Generator().manual_seed(seed + 1000)
    with torch.no_grad():
        errors = []
        for _ in range(4):
            rig = turned_rig(studio, held_out)
            errors.append(((image(base, roughness, metallic, rig) - image(*true, rig)) ** 2).mean())
    result = {
        "variant": variant,
        "base_std": round(base[seen].std(0).mean().item(), 4),
        "base_mean": [round(c, 4) for c in base[seen].mean(0).tolist()],
        "base_error": round((base[seen] - true[0][seen]).abs().mean().item(), 4),
        "roughness_error": round((roughness[seen] - TRUE_ROUGHNESS).abs().mean().item(), 4),
        "metallic_error": round((metallic[seen] - TRUE_METALLIC).abs().mean().item(), 4),
        "relit_rmse": round(torch.stack(errors).mean().sqrt().item(), 4),
        "final_loss": float(f"{loss.item():.3g}"), "seconds": round(seconds, 1), "seen_vertices": int(seen.sum()),
    }
    if variant == "learnt":
        result["learnt_key_direction"] = [round(c, 3) for c in
                                          torch.nn.functional.normalize(light_directions[0].detach(), dim=0).tolist()]
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--size", type=int, default=64, help="image side in pixels")
    parser.add_argument("--views", type=int, default=6)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--variants", nargs="*", default=["fixed", "turned", "learnt"],
                        choices=("fixed", "turned", "learnt"))
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run from a checkout without installing
    import torch

    torch.set_num_threads(args.threads)
    results = [fit(variant, args.steps, args.size, args.views, args.seed) for variant in args.variants]
    print(json.dumps({"steps": args.steps, "size": args.size, "views": args.views, "seed": args.seed,
                      "truth": {"base": TRUE_BASE, "roughness": TRUE_ROUGHNESS, "metallic": TRUE_METALLIC},
                      "results": results}))


if __name__ == "__main__":
    main()
