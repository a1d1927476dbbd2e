"""Geomview OFF (ascii): ``[C][N]OFF`` headers, counts on the header line or the next, polygons.

Read here rather than by trimesh, whose OFF reader drops the colours of ``COFF`` files and fails on
files that mix polygon sizes.
"""

from __future__ import annotations

import numpy as np

from text2mesh.errors import MeshError
from text2mesh.io.raw import RawMesh

__all__ = ["read_off"]


def read_off(data: bytes, source: str, resolver=None) -> RawMesh:
    """Parse ascii OFF bytes (vertex lines ``x y z [nx ny nz] [r g b [a]]``, face lines ``n i1 .. in``)."""
    lines = [line.partition("#")[0].split() for line in data.decode("latin-1").splitlines()]
    lines = [line for line in lines if line]
    if not lines or not lines[0][0].endswith("OFF"):
        raise MeshError(f"{source}: not an OFF file (no OFF header line); check the file or its extension")
    keyword = lines[0][0]
    if "BINARY" in (t.upper() for t in lines[0][1:]) or keyword.startswith(("4", "n")):
        raise MeshError(f"{source}: only 3D ascii OFF is supported, this is {' '.join(lines[0])}; "
                        "convert it to ascii OFF, PLY or OBJ")
    counts, body = (lines[0][1:], lines[1:]) if len(lines[0]) > 1 else (lines[1] if len(lines) > 1 else [], lines[2:])
    try:
        vertex_count, face_count = int(counts[0]), int(counts[1])
    except (IndexError, ValueError):
        raise MeshError(f"{source}: OFF counts line must be 'vertices faces edges'; re-export the file") from None
    if len(body) < vertex_count + face_count:
        raise MeshError(f"{source}: OFF declares {vertex_count} vertices and {face_count} faces but has only "
                        f"{len(body)} data lines; the file is truncated, re-export it")
    try:
        rows = [[float(t) for t in line] for line in body[:vertex_count]]
        polygons = [[int(t) for t in line[1:1 + int(line[0])]] for line in body[vertex_count:vertex_count + face_count]]
    except ValueError:
        raise MeshError(f"{source}: OFF data line is not numeric; re-export the file") from None
    sizes = np.array([len(p) for p in polygons], dtype=np.int64)
    if any(len(r) < 3 for r in rows) or any(int(line[0]) > len(line) - 1 for line in body[vertex_count:][:face_count]):
        raise MeshError(f"{source}: an OFF vertex or face line is too short; re-export the file")
    vertices = np.array([r[:3] for r in rows], dtype=np.float64).reshape(-1, 3)
    colors, first = None, 6 if "N" in keyword else 3
    if "C" in keyword and rows and all(len(r) >= first + 3 for r in rows):
        colors = np.array([r[first:first + 3] for r in rows], dtype=np.float64)
        colors = np.clip(colors / 255.0 if colors.max() > 1.0 else colors, 0, 1).astype(np.float32)
    corners = np.array([i for p in polygons for i in p], dtype=np.int64)
    return RawMesh(vertices, sizes, corners, colors)
