"""Repair benchmark on a scan-sized mesh: welding for shading and consistent winding; prints JSON.

    python bench/repair.py [--subdivisions 7] [--flipped 0.3] [--trimesh]

The mesh is an icosphere (subdivision 7: 328k faces) with a share of its faces re-wound, once
indexed and once split along the plane x = 0 as an exporter splits a UV seam. ``--trimesh`` also
times trimesh's own ``repair.fix_winding`` on the same faces (tens of seconds at this size).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import trimesh

from text2mesh.io import mesh_from_arrays
from text2mesh.io.procedural import icosphere
from text2mesh.io.weld import weld_map
from text2mesh.io.winding import orient_faces


def _timed(function):
    start = time.perf_counter()
    value = function()
    return value, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--subdivisions", type=int, default=7)
    parser.add_argument("--flipped", type=float, default=0.3, help="share of faces re-wound before the repair")
    parser.add_argument("--trimesh", action="store_true", help="also time trimesh.repair.fix_winding")
    args = parser.parse_args()
    vertices, faces = icosphere(args.subdivisions)
    flipped = np.random.default_rng(0).random(len(faces)) < args.flipped
    mixed = faces.copy()
    mixed[flipped] = faces[flipped][:, [0, 2, 1]]
    right = vertices[faces].mean(1)[:, 0] > 0
    seam = np.intersect1d(faces[right], faces[~right])
    copies = np.arange(len(vertices))
    copies[seam] = len(vertices) + np.arange(len(seam))
    split_faces = mixed.copy()
    split_faces[right] = copies[mixed[right]]
    split = np.concatenate([vertices, vertices[seam]])

    weld, weld_s = _timed(lambda: weld_map(split))
    (repaired, rewound), orient_s = _timed(lambda: orient_faces(split, split_faces, weld))
    mesh, build_s = _timed(lambda: mesh_from_arrays(split, split_faces, frame="sphere"))
    results = {"faces": len(faces), "vertices": len(split), "seam_copies": len(seam),
               "faces_rewound": rewound, "restored": bool(np.array_equal(repaired[~right], faces[~right])),
               "weld_s": round(weld_s, 3), "orient_s": round(orient_s, 3),
               "mesh_from_arrays_s": round(build_s, 3), "welded_positions": mesh.report.welded_positions}
    if args.trimesh:
        soup = trimesh.Trimesh(vertices, mixed.copy(), process=False)
        _, results["trimesh_fix_winding_s"] = _timed(lambda: trimesh.repair.fix_winding(soup))
        results["trimesh_fix_winding_s"] = round(results["trimesh_fix_winding_s"], 3)
    print(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
