"""Texture benchmark: xatlas unwrap and the bakes of a procedural mesh; prints one JSON object per size.

    python bench/texture.py [--faces 50000] [--sizes 1024 2048] [--threads 1]

``unwrap_s`` is xatlas (charts and packing at that resolution), ``bake_s`` the interpolate bake
(UV rasterization, evaluation, dilation: ``stages_s``), ``field_bake_s`` the field bake with the
paper's field (256 Fourier features, width 256) at every texel (first size only), ``write_s`` the PNG maps, GLB
and OBJ + MTL. A vase of revolution stands in for a scanned mesh.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from text2mesh.io.uv import unwrap  # noqa: E402
from text2mesh.pipeline.field.build import build_field  # noqa: E402
from text2mesh.pipeline.outputs.texture_bake import bake_maps  # noqa: E402
from text2mesh.pipeline.outputs.textured import write_textured  # noqa: E402
from text2mesh.pipeline.run.folders import RunFolder  # noqa: E402
from text2mesh.pipeline.settings.stylize import FieldConfig  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from iteration import bench_mesh  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, default=50_000)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1024, 2048])
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    mesh = bench_mesh(args.faces)
    colors = np.clip(mesh.vertices * 0.4 + 0.5, 0, 1).astype(np.float32)
    displacement = (0.02 * np.sin(8 * mesh.vertices[:, 1])).astype(np.float32)
    model = build_field(FieldConfig(), torch.from_numpy(mesh.vertices), seed=0)

    def field_style(points):
        style = model(points, None)
        return style.colors, style.displacement

    for size in args.sizes:
        start = time.perf_counter()
        layout = unwrap(mesh.vertices, mesh.faces, size)
        unwrap_s = time.perf_counter() - start
        start = time.perf_counter()
        bake = bake_maps(mesh.vertices, mesh.normals, mesh.faces, layout,
                         size=size, colors=colors, displacement=displacement)
        bake_s = time.perf_counter() - start
        start = time.perf_counter()
        with tempfile.TemporaryDirectory() as folder:
            write_textured(RunFolder(folder).textured, bake, mesh.vertices, mesh.normalization)
        write_s = time.perf_counter() - start
        field_s = None
        if size == args.sizes[0]:  # the paper's MLP at every texel: minutes on a CPU at the larger sizes
            start = time.perf_counter()
            bake_maps(mesh.vertices, mesh.normals, mesh.faces, layout,
                      size=size, colors=colors, displacement=displacement, field_style=field_style)
            field_s = round(time.perf_counter() - start, 2)
        print(json.dumps({"faces": int(len(mesh.faces)), "size": size, "charts": layout.charts,
                          "copy_vertices": int(len(layout.vertex_map)), "texels_covered": float(bake.coverage.mean()),
                          "unwrap_s": round(unwrap_s, 2), "bake_s": round(bake_s, 2),
                          "stages_s": {k: round(v, 2) for k, v in bake.seconds.items()},
                          "field_bake_s": field_s, "write_s": round(write_s, 2),
                          "threads": torch.get_num_threads()}), flush=True)


if __name__ == "__main__":
    main()
