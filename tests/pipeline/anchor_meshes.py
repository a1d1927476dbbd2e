"""Spheres that look different from one side only: the anchor search's acceptance fixtures."""

import math

import numpy as np

from tests.common import procedural
from text2mesh.io import mesh_from_arrays

GRAY = 0.5
BLUE = (0.10, 0.24, 0.88)
YELLOW = (0.96, 0.88, 0.10)


def direction(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit vector toward a camera at these angles (azimuth 0 on +x, 90 on +z, +y up)."""
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(e) * math.cos(a), math.sin(e), math.cos(e) * math.sin(a)])


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Angle in degrees between two vectors."""
    cosine = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(float(np.clip(cosine, -1.0, 1.0))))


def striped_on_one_side(side: np.ndarray, subdivisions: int = 4):
    """A gray sphere whose half facing ``side`` carries blue and yellow horizontal stripes.

    Returns:
        (mesh, colors [V, 3] float32).
    """
    mesh = mesh_from_arrays(*procedural.icosphere(subdivisions))
    points = mesh.vertices.astype(np.float64)
    facing = points @ side / np.linalg.norm(points, axis=1) / np.linalg.norm(side)
    weight = np.clip((facing - 0.1) / 0.2, 0.0, 1.0)[:, None]  # soft edge around the half
    stripe = (np.sin(2 * math.pi * 3.0 * points[:, 1]) > 0)[:, None]
    pattern = np.where(stripe, np.float64(BLUE), np.float64(YELLOW))
    colors = (1 - weight) * GRAY + weight * pattern
    return mesh, colors.astype(np.float32)


def bumpy_on_one_side(side: np.ndarray, subdivisions: int = 5, seed: int = 0):
    """A smooth sphere whose half facing ``side`` is covered with bumps along the normals."""
    vertices, faces = procedural.icosphere(subdivisions)
    points = vertices.astype(np.float64)
    unit = points / np.linalg.norm(points, axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    frequencies = rng.normal(0.0, 9.0, size=(3, 24))
    phases = rng.uniform(0, 2 * math.pi, 24)
    bumps = np.sin(unit @ frequencies + phases).sum(axis=1) / math.sqrt(24)
    weight = np.clip((unit @ side / np.linalg.norm(side) - 0.1) / 0.2, 0.0, 1.0)
    displaced = points + (0.04 * weight * bumps)[:, None] * unit
    return mesh_from_arrays(displaced.astype(np.float32), faces)
