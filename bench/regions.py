"""Which masking lets each region's prompt style only its region: the measurement behind --region's design.

    OMP_NUM_THREADS=1 python bench/regions.py [--iterations 60] [--seeds 0 1 2] [--designs heads+own ...]

A procedural sphere in three bands (OBJ groups left, middle, right; they share their border
vertices) is stylized with the demo encoder: --region left "a red sphere", --region right "a blue
sphere" and the global prompt "a green sphere" for the middle, --no-progressive, anchor 90 15.
Once per design:
    heads+own    one colour/displacement branch per region over the field's shared trunk, and a
                 region's term trains its own vertices only (the default)
    heads+all    one branch per region, but every term trains every vertex (each branch then
                 also learns from the renders of the other regions' prompts)
    shared+own   one branch for all; a region's term trains its own vertices only
    shared+all   one branch for all; every term trains every vertex (no masking at all)
Prints one JSON object per design:
    seed, design, iterations, seconds
    lead        per band, how far its wanted channel (R, G, B) leads the other two in the mean
                colour of its interior vertices in mesh.ply (1 is pure, below 0 another colour wins)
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
from text2mesh.pipeline.settings.stylize import StylizeConfig, EncoderConfig, FieldConfig, OptimConfig, OutputConfig, ViewConfig  # noqa: E402
from text2mesh.pipeline.stylize import stylize  # noqa: E402

DESIGNS = {"heads+own": (True, "own"), "heads+all": (True, "all"), "shared+own": (False, "own"),
           "shared+all": (False, "all")}
WANTED = {"left": 0, "middle": 1, "right": 2}  # red, green, blue


def band_leads(mesh_file: Path, labels: np.ndarray) -> dict[str, float]:
    """Per band, the lead of its wanted channel in the mean colour of its interior vertices (those
    whose faces all lie in the band: the one-ring at a border blends the two styles by design)."""
    mesh = load_mesh(mesh_file, frame=None)
    face_band = labels[mesh.face_map]
    leads = {}
    for index, (name, channel) in enumerate(WANTED.items()):
        inside, outside = np.zeros(len(mesh.vertices), bool), np.zeros(len(mesh.vertices), bool)
        inside[mesh.faces[face_band == index]] = True
        outside[mesh.faces[face_band != index]] = True
        mean = mesh.colors[inside & ~outside].mean(axis=0)
        leads[name] = round(float(mean[channel] - max(mean[c] for c in range(3) if c != channel)), 4)
    return leads


def run_design(name: str, mesh_file: Path, labels: np.ndarray, out: Path, iterations: int, seed: int) -> dict:
    heads, gradient = DESIGNS[name]
    config = StylizeConfig(
        mesh=str(mesh_file), prompt="a green sphere", regions=(("left", "a red sphere"), ("right", "a blue sphere")),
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
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--designs", nargs="+", default=list(DESIGNS), choices=list(DESIGNS))
    args = parser.parse_args()
    vertices, faces, labels, names = procedural.banded_sphere()
    with tempfile.TemporaryDirectory() as folder:
        mesh_file = Path(folder) / "bands.obj"
        mesh_file.write_text(procedural.parts_obj(vertices, faces, labels, names))
        labels = np.sort(labels)  # the file lists the faces group by group: the label of each of its polygons
        for seed in args.seeds:
            for name in args.designs:
                print(json.dumps({"seed": seed, **run_design(name, mesh_file, labels, Path(folder) / name,
                                                             args.iterations, seed)}), flush=True)


if __name__ == "__main__":
    main()
