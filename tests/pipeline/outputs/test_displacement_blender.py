"""The textures tutorial's Blender step, done in Blender: a Displace modifier fed the textured copy's
displacement.png (Non-Color, UV coordinates, along the normal, midlevel 0.5, the strength the copy
records) moves the undisplaced copy onto the stylized mesh.

The mesh is a sphere of 2.6k vertices with a wavy relief, in a file frame that is moved and scaled
(the maps are in file units); Blender 3.4's OBJ importer reads the copy, and the modifier's
evaluated vertices are compared with the displaced vertex each one is a copy of. Measured at 1024
texels: median 0.05%, 99th percentile 1.9%, worst 3.5% of the relief's height. The worst are the copies
of a vertex on a seam, whose normal in Blender sees only its own chart's faces (they move askew; the
other vertices are all within 0.14%). The bounds
below leave room for another Blender's texture sampling, not for a wrong sign, scale or midlevel
(each of those is a whole relief off).
"""

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from tests.blender import run_blender
from tests.common import procedural
from text2mesh.io import mesh_from_arrays
from text2mesh.io.mesh import Normalization
from text2mesh.io.uv import unwrap
from text2mesh.pipeline.outputs.texture_bake import bake_maps
from text2mesh.pipeline.outputs.textured import write_textured
from text2mesh.pipeline.run.folders import RunFolder

pytestmark = pytest.mark.slow
SIZE = 1024

DISPLACE = r'''
import json
import sys

import bpy

obj_file, image_file, strength, out = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.wm.obj_import(filepath=obj_file)
(copy,) = [o for o in bpy.context.scene.objects if o.type == "MESH"]


def evaluated_vertices():
    evaluated = copy.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    points = [list(evaluated.matrix_world @ vertex.co) for vertex in mesh.vertices]
    evaluated.to_mesh_clear()
    return points


before = evaluated_vertices()
texture = bpy.data.textures.new("displacement", type="IMAGE")
texture.image = bpy.data.images.load(image_file)
texture.image.colorspace_settings.name = "Non-Color"
modifier = copy.modifiers.new("Displace", "DISPLACE")
modifier.texture = texture
modifier.texture_coords = "UV"
modifier.uv_layer = copy.data.uv_layers[0].name
modifier.direction = "NORMAL"
modifier.mid_level = 0.5
modifier.strength = float(strength)
with open(out, "w") as stream:
    json.dump({"before": before, "after": evaluated_vertices()}, stream)
'''


def _from_blender(points) -> np.ndarray:
    """Blender's Z-up world coordinates back to the file's Y-up ones (the OBJ importer's default axes)."""
    points = np.asarray(points, dtype=np.float64)
    return np.stack([points[:, 0], points[:, 2], -points[:, 1]], axis=1)


def test_blenders_displace_modifier_on_the_displacement_map_gives_the_stylized_mesh(tmp_path):
    mesh = mesh_from_arrays(*procedural.icosphere(4), frame="sphere")
    vertices = mesh.vertices
    relief = 0.05 * np.sin(4 * vertices[:, 0]) * np.cos(3 * vertices[:, 1]) + 0.02 * vertices[:, 2]
    bake = bake_maps(vertices, mesh.normals, mesh.faces, unwrap(vertices, mesh.faces, SIZE), size=SIZE,
                     colors=np.full_like(vertices, 0.5), displacement=relief)
    frame = Normalization(center=np.array([1.0, -2.0, 0.5]), scale=3.0)
    copy = RunFolder(tmp_path / "run").textured
    strength = write_textured(copy, bake, vertices, frame).record["displacement"]["strength"]
    undisplaced = frame.to_original(vertices)
    stylized = frame.to_original(vertices + relief[:, None] * mesh.normals)
    height = np.linalg.norm(stylized - undisplaced, axis=1).max()

    script, out = tmp_path / "displace.py", tmp_path / "displaced.json"
    script.write_text(DISPLACE)
    run_blender(script, str(copy.obj), str(copy.displacement), repr(strength), str(out), cwd=tmp_path)
    report = json.loads(out.read_text())
    before, after = _from_blender(report["before"]), _from_blender(report["after"])

    offset, source = cKDTree(undisplaced).query(before)  # the input vertex each copy vertex (seams split) is
    assert offset.max() < 1e-5 and len(before) > len(vertices)
    error = np.linalg.norm(after - stylized[source], axis=1) / height
    unmoved = np.linalg.norm(before - stylized[source], axis=1) / height
    assert np.median(error) < 0.005 and np.percentile(error, 99) < 0.06 and error.max() < 0.10, (
        np.median(error), np.percentile(error, 99), error.max())
    assert np.median(error) < np.median(unmoved) / 20  # the modifier did move the vertices, by the relief
