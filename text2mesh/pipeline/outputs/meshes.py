"""The stylized mesh of a run, written as mesh.ply, mesh.obj and mesh.glb in the input file's frame."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from text2mesh.io import save_mesh

__all__ = ["save_meshes"]


def save_meshes(mesh, vertices: np.ndarray, colors: np.ndarray, paths: Iterable[Path],
                roughness: np.ndarray | None = None, metallic: np.ndarray | None = None) -> list[Path]:
    """Write the stylized mesh to each of ``paths`` (a folder's mesh.ply, mesh.obj and mesh.glb) in the input
    file's frame.

    Args:
        mesh: the loaded :class:`~text2mesh.io.Mesh` (its normalization maps back to the file's frame).
        vertices: [V, 3] float, the displaced normalized vertices.
        colors: [V, 3] float in [0, 1], vertex colours (the base colour with a material).
        paths: the files; the suffix picks the format.
        roughness, metallic: [V] float in [0, 1], both or neither (``--material pbr``): PLY
            vertex properties, and the GLB material's factors (their means); see
            :func:`~text2mesh.io.save_mesh`.

    Returns:
        The written paths.
    """
    stylized = dataclasses.replace(mesh, vertices=np.asarray(vertices, dtype=np.float32))
    material = {} if roughness is None and metallic is None else {
        "roughness": None if roughness is None else np.asarray(roughness, dtype=np.float32),
        "metallic": None if metallic is None else np.asarray(metallic, dtype=np.float32)}
    paths = list(paths)
    for path in paths:
        save_mesh(stylized, path, colors=np.asarray(colors, dtype=np.float32), **material)
    return paths
