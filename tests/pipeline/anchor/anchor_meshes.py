"""Spheres that look different from one side only: the anchor search's acceptance fixtures."""

import math

import numpy as np

from tests.common import procedural
from text2mesh.io import mesh_from_arrays, reframe, vertex_normals
from tools.demo_encoder import data as demo_data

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
        (mesh in the stylize frame (see :func:`text2mesh.io.reframe`), colors [V, 3] float32).
    """
    mesh = mesh_from_arrays(*procedural.icosphere(subdivisions))
    points = mesh.vertices.astype(np.float64)
    facing = points @ side / np.linalg.norm(points, axis=1) / np.linalg.norm(side)
    weight = np.clip((facing - 0.1) / 0.2, 0.0, 1.0)[:, None]  # soft edge around the half
    stripe = (np.sin(2 * math.pi * 3.0 * points[:, 1]) > 0)[:, None]
    pattern = np.where(stripe, np.float64(BLUE), np.float64(YELLOW))
    colors = (1 - weight) * GRAY + weight * pattern
    return reframe(mesh, "sphere"), colors.astype(np.float32)


def bumpy_on_one_side(side: np.ndarray, subdivisions: int = 5, seed: int = 1):
    """A smooth sphere whose half facing ``side`` carries the demo world's bumps (its own notion of
    "bumpy": :func:`tools.demo_encoder.data.vertex_fields` of a bumpy style), the rest smooth;
    in the stylize frame."""
    vertices, faces = procedural.icosphere(subdivisions)
    normals = vertex_normals(vertices, faces)
    bumpy = demo_data.Style("sphere", "plain", (), True, seed)
    displacement = demo_data.vertex_fields(bumpy, vertices, normals).displacement
    unit = vertices / np.linalg.norm(vertices, axis=1, keepdims=True)
    weight = np.clip((unit @ side / np.linalg.norm(side) - 0.1) / 0.2, 0.0, 1.0)
    displaced = vertices + (weight * displacement)[:, None] * normals
    return mesh_from_arrays(displaced.astype(np.float32), faces, frame="sphere")
