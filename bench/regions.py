"""Which masking lets each region's prompt style only its region: the measurement behind --region's design.

    OMP_NUM_THREADS=1 python bench/regions.py [--iterations 60] [--seed 0] [--designs heads+own ...]

A procedural sphere in three bands (OBJ groups top, middle, bottom; they share their border
vertices) is stylized with the demo encoder: --region top "a red sphere", --region bottom "a blue
sphere" and the global prompt "a green sphere" for the middle, --no-progressive, anchor 90 15.
Once per design:
    heads+own    one colour/displacement branch per region over the field's shared trunk, and a
                 region's term trains its own vertices only (the default)
    shared+own   one branch for all; a region's term trains its own vertices only
    shared+all   one branch for all; every term trains every vertex (no masking at all)
Prints one JSON object per design:
    design, iterations, seconds
    lead        per band, how far its wanted channel (R, B, G) leads the other two in the mean
                vertex colour of mesh.ply (1 is pure, below 0 another colour wins)
    final_score the run's clean final score per target ("text: ..." and "region ...")
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from text2mesh.io import load_mesh, procedural  # noqa: E402
from text2mesh.pipeline.config import StylizeConfig, EncoderConfig, FieldConfig, OptimConfig, OutputConfig, ViewConfig  # noqa: E402
from text2mesh.pipeline.stylize import stylize  # noqa: E402

DESIGNS = {"heads+own": (True, "own"), "shared+own": (False, "own"), "shared+all": (False, "all")}
WANTED = {"top": 0, "middle": 1, "bottom": 2}  # red, green, blue


def band_leads(mesh_file: Path, labels: np.ndarray) -> dict[str, float]:
    """Per band, the lead of its wanted channel in the mean colour of its faces' corners."""
    mesh = load_mesh(mesh_file, frame=None)
    leads = {}
    for index, (name, channel) in enumerate(WANTED.items()):
        mean = mesh.colors[mesh.faces[labels[mesh.face_map] == index].reshape(-1)].mean(axis=0)
        leads[name] = round(float(mean[channel] - max(mean[c] for c in range(3) if c != channel)), 4)
    return leads


def run_design(name: str, mesh_file: Path, labels: np.ndarray, out: Path, iterations: int, seed: int) -> dict:
    heads, gradient = DESIGNS[name]
    config = StylizeConfig(
        mesh=str(mesh_file), prompt="a green sphere", regions=(("top", "a red sphere"), ("bottom", "a blue sphere")),
        region_heads=heads, region_gradient=gradient, out=str(out), overwrite=True,
        network=dataclasses.replace(FieldConfig(), progressive=False),
        views=dataclasses.replace(ViewConfig(), anchor=(90.0, 15.0)),
        optimizer=dataclasses.replace(OptimConfig(), iterations=iterations, seed=seed),
        clip=dataclasses.replace(EncoderConfig(), encoder="demo"),
        output=dataclasses.replace(OutputConfig(), progress=False, turntable_frames=0, texture=0, preview_every=0))
    began = time.perf_counter()
    result = stylize(config)
    return {"design": name, "iterations": iterations, "seconds": round(time.perf_counter() - began, 1),
            "lead": band_leads(out / "mesh.ply", labels),
            "final_score": {**result.final_score.targets, **{f"region {k}": v for k, v in result.final_score.regions.items()}}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--designs", nargs="+", default=list(DESIGNS), choices=list(DESIGNS))
    args = parser.parse_args()
    vertices, faces, labels, names = procedural.banded_sphere()
    with tempfile.TemporaryDirectory() as folder:
        mesh_file = Path(folder) / "bands.obj"
        mesh_file.write_text(procedural.parts_obj(vertices, faces, labels, names))
        labels = np.sort(labels)  # the file lists the faces group by group: the label of each of its polygons
        for name in args.designs:
            print(json.dumps(run_design(name, mesh_file, labels, Path(folder) / name, args.iterations, args.seed)),
                  flush=True)


if __name__ == "__main__":
    main()
