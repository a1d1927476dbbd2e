"""A stylize-like output folder for the viewer tests, and pixel statistics of screenshots."""

import json

import numpy as np
from PIL import Image

from tests.common import procedural
from text2mesh.io import mesh_from_arrays, save_mesh
from text2mesh.pipeline.run.folders import RunFolder

RED = (0.9, 0.05, 0.05)


def make_output_folder(root):
    """``root/out`` with a red sphere as mesh.ply and a config.json naming a gray cube as the input."""
    original = root / "input.obj"
    save_mesh(mesh_from_arrays(*procedural.cube()), original)
    sphere = mesh_from_arrays(*procedural.icosphere(3))
    folder = root / "out"
    save_mesh(sphere, folder / "mesh.ply", np.tile(np.float32(RED), (len(sphere.vertices), 1)))
    (folder / "config.json").write_text(json.dumps({"mesh": str(original), "prompt": "a red sphere"}))
    return folder


def make_material_folder(root):
    """``root/pbr`` like :func:`make_output_folder`, its sphere a golden metal whose roughness rises with height."""
    folder = make_output_folder(root)
    sphere = mesh_from_arrays(*procedural.icosphere(3))
    height = (sphere.vertices[:, 1] - sphere.vertices[:, 1].min()) / np.ptp(sphere.vertices[:, 1])
    gold = np.tile(np.float32([0.95, 0.75, 0.3]), (len(sphere.vertices), 1))
    save_mesh(sphere, folder / "mesh.ply", gold, roughness=(0.15 + 0.6 * height).astype(np.float32),
              metallic=np.full(len(sphere.vertices), 0.9, np.float32))
    return folder


def load_rgb(path) -> np.ndarray:
    with Image.open(path) as image:
        return np.asarray(image.convert("RGB")).astype(np.float32) / 255


def red_fraction(image: np.ndarray) -> float:
    """Share of pixels that are clearly red (the sphere's colour under any shading)."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return float(np.mean((r > 0.1) & (r > 3 * g) & (r > 3 * b)))


def foreground(image: np.ndarray) -> np.ndarray:
    """[H, W] bool: pixels that differ from the image's most common (background) colour."""
    flat = np.round(image.reshape(-1, 3) * 255).astype(int)
    values, counts = np.unique(flat, axis=0, return_counts=True)
    background = values[np.argmax(counts)]
    return (np.abs(flat - background).max(axis=1) > 12).reshape(image.shape[:2])


def gray_pixels(image: np.ndarray) -> np.ndarray:
    """[H, W] bool: lit foreground pixels without colour (plain gray geometry under white light)."""
    spread = image.max(axis=-1) - image.min(axis=-1)
    return foreground(image) & (spread < 0.04) & (image.max(axis=-1) > 0.15)


def gray_fraction(image: np.ndarray) -> float:
    """Share of the lit foreground pixels that are gray."""
    lit = foreground(image) & (image.max(axis=-1) > 0.15)
    return float(gray_pixels(image).sum() / max(lit.sum(), 1))


def red_columns(image: np.ndarray) -> np.ndarray:
    """[W] bool: which image columns hold red pixels."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return ((r > 0.1) & (r > 3 * g) & (r > 3 * b)).any(axis=0)


def make_textured_folder(root):
    """``root/textured``: a sphere whose colours vary over it, as mesh.ply and as a baked textured copy."""
    from text2mesh.io.mesh import Normalization
    from text2mesh.io.uv import unwrap
    from text2mesh.pipeline.outputs.texture_bake import bake_maps
    from text2mesh.pipeline.outputs.textured import write_textured

    sphere = mesh_from_arrays(*procedural.icosphere(3), frame=None)
    colors = np.clip(np.column_stack([0.5 + sphere.vertices[:, 0], 0.3 + 0.0 * sphere.vertices[:, 1],
                                      0.5 + sphere.vertices[:, 1]]), 0, 1).astype(np.float32)
    folder = root / "textured"
    save_mesh(sphere, folder / "mesh.ply", colors)
    layout = unwrap(sphere.vertices, sphere.faces, 256)
    bake = bake_maps(sphere.vertices, sphere.normals, sphere.faces, layout,
                     size=256, colors=colors, displacement=np.zeros(len(colors)))
    write_textured(RunFolder(folder).textured, bake, sphere.vertices, Normalization())
    return folder
