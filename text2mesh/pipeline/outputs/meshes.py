"""The stylized mesh of a run, written as mesh.ply, mesh.obj and mesh.glb in the input file's frame."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from text2mesh.io import save_mesh
from text2mesh.pipeline.run.files import FILE_NAMES

__all__ = ["save_meshes"]


def save_meshes(mesh, vertices: np.ndarray, colors: np.ndarray, directory: str | os.PathLike) -> list[Path]:
    """Write the stylized mesh as mesh.ply, mesh.obj and mesh.glb in the input file's frame.

    Args:
        mesh: the loaded :class:`~text2mesh.io.Mesh` (its normalization maps back to the file's frame).
        vertices: [V, 3] float, the displaced normalized vertices.
        colors: [V, 3] float in [0, 1], vertex colours.
        directory: the output directory.

    Returns:
        The written paths.
    """
    stylized = dataclasses.replace(mesh, vertices=np.asarray(vertices, dtype=np.float32))
    paths = [Path(directory) / FILE_NAMES[key] for key in ("ply", "obj", "glb")]
    for path in paths:
        save_mesh(stylized, path, colors=np.asarray(colors, dtype=np.float32))
    return paths
