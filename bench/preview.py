"""Cost of the live preview (stylize --preview-every) against the iteration it interrupts.

    python bench/preview.py [--faces 30000 100000] [--repeats 5] [--encoder demo]

Prints one JSON object per mesh size:
    faces, vertices, encoder
    preview_s           median wall time of one preview: the field on every vertex (no gradient), the
                        displacement and re-normalization, preview.ply and preview.json written
    ply_bytes           size of preview.ply
    iteration_s         median wall time of one iteration of the default recipe with the encoder given
    share_at_default    preview_s / (iteration_s x 30): its share of the run at the default interval
                        (about every 2% of a 1500-iteration run)
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.iteration import bench_mesh  # noqa: E402
from text2mesh.encoders import load_encoder  # noqa: E402
from text2mesh.io.statistics import outward_closed  # noqa: E402
from text2mesh.pipeline.field.build import build_field  # noqa: E402
from text2mesh.pipeline.run.folders import RunFolder  # noqa: E402
from text2mesh.pipeline.run.watch import preview_interval, write_preview  # noqa: E402
from text2mesh.pipeline.settings.stylize import StylizeConfig, ViewConfig  # noqa: E402
from text2mesh.pipeline.train.prepare import Scene  # noqa: E402
from text2mesh.pipeline.train.step import iteration_step, stylized_geometry  # noqa: E402


def bench_preview(faces: int, repeats: int, encoder_name: str) -> dict:
    mesh = bench_mesh(faces)
    encoder = load_encoder(encoder_name, None)
    config = StylizeConfig(mesh="bench", prompt="a vase made of wicker", views=ViewConfig(anchor=(90.0, 15.0)))
    scene = Scene(mesh=mesh, vertices=torch.as_tensor(mesh.vertices), normals=torch.as_tensor(mesh.normals),
                  faces=torch.as_tensor(mesh.faces), encoder=encoder, targets=encoder.encode_text([config.prompt]),
                  anchor=config.views.anchor, render_size=encoder.image_size,
                  cull_backfaces=outward_closed(mesh.vertices, mesh.faces))
    model = build_field(config.network, scene.vertices, seed=0, iterations=config.optimizer.iterations)
    generator = torch.Generator().manual_seed(0)
    previews, iterations = [], []
    with tempfile.TemporaryDirectory() as folder:
        for index in range(repeats + 1):  # the first of each is a warm-up
            start = time.perf_counter()
            with torch.no_grad():
                style, displaced = stylized_geometry(model, scene, 100)
            write_preview(RunFolder(folder).preview, mesh, displaced.numpy(), style.colors.numpy(), iteration=100, iterations=1500,
                          similarity=0.25)
            preview_s = time.perf_counter() - start
            start = time.perf_counter()
            model.zero_grad(set_to_none=True)
            iteration_step(model, scene, config, generator, step=100)
            iteration_s = time.perf_counter() - start
            if index:
                previews.append(preview_s)
                iterations.append(iteration_s)
        ply_bytes = RunFolder(folder).preview.mesh.stat().st_size
    preview_s, iteration_s = statistics.median(previews), statistics.median(iterations)
    every = preview_interval(None, config.optimizer.iterations)
    return {"faces": int(len(mesh.faces)), "vertices": int(len(mesh.vertices)), "encoder": encoder_name,
            "preview_s": round(preview_s, 4), "ply_bytes": ply_bytes, "iteration_s": round(iteration_s, 4),
            "default_interval": every, "share_at_default": round(preview_s / (iteration_s * every), 5)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--faces", type=int, nargs="+", default=(30000, 100000))
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--encoder", default="demo", help="the encoder of the iteration compared with (default: demo)")
    args = parser.parse_args(argv)
    for faces in args.faces:
        print(json.dumps(bench_preview(faces, args.repeats, args.encoder)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
