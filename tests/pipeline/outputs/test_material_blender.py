"""Blender (installed by scripts/bootstrap.sh) imports a ``--material pbr`` textured copy: its glTF importer and its
OBJ importer both link the maps into the Principled BSDF.

Blender runs headless on a probe script that imports one file into an empty scene and prints, for each
Principled BSDF, what feeds its inputs (the node types upstream and the images they read). What Blender
3.4.1 (Debian 12) does, as asserted here: the glTF importer feeds Base Color from the base colour image,
Roughness and Metallic from the packed image through a Separate Color node (its Green and Blue outputs), the
Normal through a Normal Map node; the OBJ importer (``wm.obj_import``) reads ``Pr``/``Pm`` as the inputs'
values and links ``map_Pr``/``map_Pm`` to an image each, but loads those images as sRGB (so Blender
reads them darker than they are until their colour space is set to Non-Color).
"""

import json

import numpy as np
import pytest
from PIL import Image

from tests.blender import run_blender
from tests.pipeline.outputs.test_material_files import bake_pbr_sphere
from text2mesh.io.mesh import Normalization
from text2mesh.pipeline.outputs.textured import write_textured
from text2mesh.pipeline.run.folders import RunFolder

PROBE = r'''
import json
import sys

import bpy
import numpy

# Debian 12's Blender 3.4.1 glTF importer still names numpy.bool, which numpy 1.24 (Debian's) removed:
# give this Blender session the alias back (the importer means the builtin bool by it).
if not hasattr(numpy, "bool"):
    numpy.bool = bool


def upstream(socket):
    """[(node type, image name, colour space, output socket)] of every node feeding ``socket``, nearest first."""
    found = []
    for link in socket.links:
        node = link.from_node
        image = getattr(node, "image", None)
        found.append([node.bl_idname, image and image.name, image and image.colorspace_settings.name,
                      link.from_socket.name])
        for other in node.inputs:
            found += upstream(other)
    return found


def channel_means(image):
    pixels = numpy.array(image.pixels[:], dtype=numpy.float64).reshape(-1, image.channels)
    return pixels[:, :3].mean(0).tolist()


path, kind = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
if kind == "glb":
    bpy.ops.import_scene.gltf(filepath=path)
else:
    bpy.ops.wm.obj_import(filepath=path)
report = {"version": bpy.app.version_string, "materials": {}}
for material in bpy.data.materials:
    for node in (material.node_tree.nodes if material.use_nodes else ()):
        if node.bl_idname == "ShaderNodeBsdfPrincipled":
            inputs = {}
            for name in ("Base Color", "Roughness", "Metallic", "Normal"):
                value = node.inputs[name].default_value
                inputs[name] = {"linked": node.inputs[name].is_linked, "from": upstream(node.inputs[name]),
                                "value": list(value) if hasattr(value, "__len__") else float(value)}
            report["materials"][material.name] = inputs
report["images"] = {image.name: channel_means(image) for image in bpy.data.images if image.size[0]}
print("PROBE " + json.dumps(report))
'''


def blender_import(path, kind: str, tmp_path) -> dict:
    """What Blender's importer of ``kind`` ("glb" or "obj") makes of ``path`` (see the probe script)."""
    script = tmp_path / "probe.py"
    script.write_text(PROBE)
    done = run_blender(script, str(path), kind, cwd=tmp_path)
    lines = [line for line in done.stdout.splitlines() if line.startswith("PROBE ")]
    assert lines, f"blender printed no report on {path.name}:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    return json.loads(lines[-1][len("PROBE "):])


@pytest.fixture(scope="module")
def copy(tmp_path_factory):
    mesh, bake = bake_pbr_sphere(size=128)
    textured = RunFolder(tmp_path_factory.mktemp("blender")).textured
    result = write_textured(textured, bake, mesh.vertices, Normalization())
    return textured, result.record["material"]


def _only_material(report: dict) -> dict:
    (inputs,) = report["materials"].values()
    return inputs


def test_blenders_gltf_importer_links_base_colour_roughness_and_metallic_to_the_images(copy, tmp_path):
    textured, _ = copy
    report = blender_import(textured.glb, "glb", tmp_path)
    inputs = _only_material(report)
    for name in ("Base Color", "Roughness", "Metallic", "Normal"):
        assert inputs[name]["linked"], (name, inputs[name])
    base = inputs["Base Color"]["from"]
    assert base[0][0] == "ShaderNodeTexImage" and base[0][2] == "sRGB"
    # roughness from the packed image's green, metallic from its blue, through one Separate Color node
    for name, channel in (("Roughness", "Green"), ("Metallic", "Blue")):
        (separate, image) = inputs[name]["from"]
        assert separate[0] in ("ShaderNodeSeparateColor", "ShaderNodeSeparateRGB") and separate[3] == channel
        assert image[0] == "ShaderNodeTexImage" and image[2] == "Non-Color"  # linear values, as glTF says
    packed_image = inputs["Roughness"]["from"][1][1]
    assert inputs["Metallic"]["from"][1][1] == packed_image != base[0][1]
    assert inputs["Normal"]["from"][0][0] == "ShaderNodeNormalMap"
    # the image Blender loaded holds what the file beside the GLB does
    packed = np.asarray(Image.open(textured.metallic_roughness), dtype=np.float64) / 255
    np.testing.assert_allclose(report["images"][packed_image], packed.reshape(-1, 3).mean(0), atol=1e-4)


def test_blenders_obj_importer_reads_pr_pm_and_links_map_pr_and_map_pm(copy, tmp_path):
    textured, means = copy
    inputs = _only_material(blender_import(textured.obj, "obj", tmp_path))
    assert inputs["Base Color"]["from"][0][:2] == ["ShaderNodeTexImage", textured.color.name]
    for name, path, mean in (("Roughness", textured.roughness, means["roughness"]),
                             ("Metallic", textured.metallic, means["metallic"])):
        assert inputs[name]["linked"] and inputs[name]["from"][0][:2] == ["ShaderNodeTexImage", path.name]
        assert inputs[name]["value"] == pytest.approx(mean, abs=1e-5)  # Pr / Pm, under the map
    assert inputs["Normal"]["from"][0][0] == "ShaderNodeNormalMap"
    # Blender 3.4's OBJ importer loads every map as sRGB, the grayscale roughness and metallic maps (and the
    # normal map) included, where they hold linear values: in Blender they read darker (0.5 as 0.21) until
    # their Color Space is set to Non-Color by hand. The glTF importer gets it right (above); this records
    # what this Blender does, so that a Blender that fixes it shows up here.
    spaces = {name: inputs[name]["from"][-1][2] for name in ("Base Color", "Roughness", "Metallic", "Normal")}
    assert spaces == {"Base Color": "sRGB", "Roughness": "sRGB", "Metallic": "sRGB", "Normal": "sRGB"}
