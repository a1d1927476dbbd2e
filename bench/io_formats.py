"""Mesh I/O benchmark: load and save times per format for a procedural mesh; prints JSON.

    python bench/io_formats.py [--faces N] [--repeats R] [--mesh EXTRA_FILE ...]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh

from text2mesh.io import load_mesh, mesh_from_arrays, save_mesh, subdivide_to_edge_length
from text2mesh.io.procedural import torus


def _best(function, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--faces", type=int, default=500_000, help="approximate triangle count")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--mesh", nargs="*", default=[], help="extra mesh files to time loading")
    args = parser.parse_args()
    side = int((args.faces / 2) ** 0.5)
    vertices, faces = torus(rings=side, segments=side)
    mesh = mesh_from_arrays(vertices, faces)
    colors = np.random.default_rng(0).random((len(mesh.vertices), 3)).astype(np.float32)
    results = {"vertices": len(mesh.vertices), "faces": len(mesh.faces), "formats": {}, "files": {}}
    with tempfile.TemporaryDirectory() as directory:
        for ext in (".ply", ".obj", ".glb"):
            path = Path(directory) / f"mesh{ext}"
            save_s = _best(lambda: save_mesh(mesh, path, colors), args.repeats)
            load_s = _best(lambda: load_mesh(path), args.repeats)
            results["formats"][ext] = {"save_s": round(save_s, 4), "load_s": round(load_s, 4),
                                       "bytes": path.stat().st_size}
        # Read-only formats, written by trimesh's exporters (Collada is slow to write: a smaller mesh).
        exported = trimesh.Trimesh(vertices, faces, process=False)
        small_torus = trimesh.Trimesh(*torus(rings=100, segments=100), process=False)
        for ext, source in ((".stl", exported), (".3mf", exported), (".off", exported), (".dae", small_torus)):
            path = Path(directory) / f"mesh{ext}"
            source.export(path)
            load_s = _best(lambda: load_mesh(path), args.repeats)
            results["formats"][ext] = {"load_s": round(load_s, 4), "faces": len(source.faces),
                                       "bytes": path.stat().st_size}
    results["mesh_from_arrays_s"] = round(_best(lambda: mesh_from_arrays(vertices, faces), args.repeats), 4)
    small = mesh_from_arrays(*torus(rings=48, segments=24))
    start = time.perf_counter()
    refined = subdivide_to_edge_length(small, 0.01)
    results["subdivide_to_edge_length"] = {"faces_in": len(small.faces), "faces_out": len(refined.faces),
                                           "seconds": round(time.perf_counter() - start, 4)}
    for name in args.mesh:
        start = time.perf_counter()
        loaded = load_mesh(name)
        results["files"][name] = {"faces": len(loaded.faces), "load_s": round(time.perf_counter() - start, 4)}
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
