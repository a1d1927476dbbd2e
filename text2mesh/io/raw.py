"""What a format reader hands over: the file's vertices and polygons exactly as stored."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from text2mesh.errors import MeshError

__all__ = ["RawMesh", "polygons_from_rows", "concatenate", "merge_identical_positions", "parts_of_labels"]


@dataclass
class RawMesh:
    """A mesh as read from a file, before any repair.

    Attributes:
        vertices: [N, 3] float64, the file's vertex list in file order.
        face_sizes: [F] int64, the number of corners of each polygon (may be < 3 for bad faces).
        corners: [sum(face_sizes)] int64, the polygons' vertex indices, concatenated (0-based,
            not yet range-checked).
        colors: [N, 3] float32 in [0, 1] or None when the file has no vertex colours.
        notes: one line per format-specific remark the repair report should show.
        texture_coordinates: the file has texture coordinates (which are not read).
        meshes: how many surface meshes (scene nodes, archive members) were merged into this one.
        strips: triangle strips decoded into triangles.
        polygons: polygons the format library triangulated before handing them over (counted
            from the file; polygons handed over whole are counted by the repair).
        parts: the file's named selections of polygons, ``"kind:name"`` (``group:legs``,
            ``material:wood``, ``node:Chair``, ``label:3``) -> [K] int64 sorted polygon indices
            (into ``face_sizes``); a polygon may be in several (its group and its material).
    """

    vertices: np.ndarray
    face_sizes: np.ndarray
    corners: np.ndarray
    colors: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)
    texture_coordinates: bool = False
    meshes: int = 1
    strips: int = 0
    polygons: int = 0
    parts: dict[str, np.ndarray] = field(default_factory=dict)


def parts_of_labels(kind: str, labels: np.ndarray) -> dict[str, np.ndarray]:
    """``{"kind:value": polygon indices}`` of a per-polygon integer label array [F] (a part per value)."""
    labels = np.asarray(labels, dtype=np.int64).reshape(-1)
    return {f"{kind}:{int(value)}": np.flatnonzero(labels == value).astype(np.int64) for value in np.unique(labels)}


def polygons_from_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(face_sizes, corners)`` of polygons that all have the same corner count.

    Args:
        rows: [F, K] integer array, one polygon per row.
    """
    rows = np.asarray(rows, dtype=np.int64)
    if rows.ndim != 2:
        rows = rows.reshape(len(rows), -1)
    return np.full(len(rows), rows.shape[1], dtype=np.int64), rows.reshape(-1)


def concatenate(parts: list[RawMesh], sources: list[str]) -> RawMesh:
    """One mesh of several, vertex lists appended in order; parts without colours get white.

    Each part's indices are checked first: once appended, a bad one would point into the next part.
    """
    if len(parts) == 1:
        return parts[0]
    for part, source in zip(parts, sources):
        if len(part.corners) and (part.corners.min() < 0 or part.corners.max() >= len(part.vertices)):
            raise MeshError(f"{source}: face indices outside its {len(part.vertices)} vertices; the file is corrupt, "
                            "re-export it")
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    polygon_offsets = np.cumsum([0] + [len(p.face_sizes) for p in parts[:-1]])
    named: dict[str, list[np.ndarray]] = {}
    for part, offset in zip(parts, polygon_offsets):
        for name, polygons in part.parts.items():
            named.setdefault(name, []).append(polygons + offset)
    corners = [p.corners + offset for p, offset in zip(parts, offsets)]
    colors = None
    if any(p.colors is not None for p in parts):
        colors = np.concatenate([np.ones((len(p.vertices), 3), np.float32) if p.colors is None else p.colors
                                 for p in parts]).astype(np.float32)
    return RawMesh(np.concatenate([p.vertices for p in parts]), np.concatenate([p.face_sizes for p in parts]),
                   np.concatenate(corners), colors, list(dict.fromkeys(n for p in parts for n in p.notes)),
                   any(p.texture_coordinates for p in parts), sum(p.meshes for p in parts),
                   sum(p.strips for p in parts), sum(p.polygons for p in parts),
                   {name: np.concatenate(pieces) for name, pieces in named.items()})


def merge_identical_positions(points: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge points at exactly the same position, numbered in order of first appearance.

    Formats that store every triangle corner separately (STL, and Collada and FBX as their
    readers hand them over) have no shared vertices; merging makes the surface connected.

    Args:
        points: [N, 3] float64.
        faces: [F, 3] int64 into ``points``.

    Returns:
        ``(unique points [M, 3], faces [F, 3] into them, kept [M] index of each in points)``.
    """
    unique, first, inverse = np.unique(points, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return unique[order], rank[inverse.reshape(-1)][faces], first[order]
