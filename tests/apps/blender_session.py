"""Run inside ``blender -b --factory-startup --python blender_session.py -- ZIP RUNS OUT.json``.

Installs and enables the add-on zip, stylizes a moved, rotated and scaled UV sphere with two material
slots and a modifier through the real CLI (the executable named by $TEXT2MESH_EXECUTABLE), then asks
for a run with an empty prompt, and writes what Blender then holds to OUT.json for the pytest side.
"""

import json
import math
import os
import sys
from pathlib import Path

import bpy

zip_path, runs, out = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
bpy.ops.preferences.addon_enable(module="text2mesh_blender")
preferences = bpy.context.preferences.addons["text2mesh_blender"].preferences
preferences.executable = os.environ["TEXT2MESH_EXECUTABLE"]
preferences.data_folder = runs

bpy.ops.mesh.primitive_uv_sphere_add(segments=16, ring_count=8, location=(1.0, 2.0, 3.0),
                                     rotation=(math.radians(30), math.radians(10), math.radians(50)))
sphere = bpy.context.active_object
sphere.scale = (1.5, 1.0, 0.8)  # the operator's scale argument scales the mesh, not the object
for name in ("Red paint", "Blue"):
    sphere.data.materials.append(bpy.data.materials.new(name))
for polygon in sphere.data.polygons:
    polygon.material_index = 1 if polygon.center.z > 0 else 0
sphere.modifiers.new("subdivide", "SUBSURF").levels = 1
bpy.context.view_layer.update()  # matrix_world follows the new scale only once the scene is evaluated


def world_box(obj):
    """Min and max corners of ``obj``'s mesh in world space (every vertex, not the local box's corners)."""
    points = [obj.matrix_world @ v.co for v in obj.data.vertices]
    return [[min(p[i] for p in points) for i in range(3)], [max(p[i] for p in points) for i in range(3)]]


def evaluated_world_box(obj):
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    points = [obj.matrix_world @ v.co for v in mesh.vertices]
    evaluated.to_mesh_clear()
    return [[min(p[i] for p in points) for i in range(3)], [max(p[i] for p in points) for i in range(3)]]


def upstream(socket):
    return [link.from_node.bl_idname for link in socket.links]


def stylize():
    try:
        return sorted(bpy.ops.text2mesh.stylize(wait=True)), None
    except RuntimeError as error:  # an operator's ERROR report reaches a script as RuntimeError
        return ["CANCELLED"], str(error)


before = {"matrix": [list(r) for r in sphere.matrix_world], "vertices": len(sphere.data.vertices),
          "materials": [m.name for m in sphere.data.materials], "box": evaluated_world_box(sphere)}
settings = bpy.context.scene.text2mesh
settings.prompt, settings.encoder, settings.iterations, settings.texture = "a striped sphere", "demo", 2, 64
settings.extra = "--turntable-frames 0 --anchor 0 20 --views 2"
bpy.ops.text2mesh.region_add(material="Red paint")
settings.regions[0].prompt = "red spotted"
returned, raised = stylize()
result = bpy.data.objects.get("Sphere (text2mesh)")
report = {"objects": sorted(o.name for o in bpy.data.objects), "returned": returned, "raised": raised,
          "status": settings.status, "run_dir": settings.run_dir, "before": before,
          "after": {"matrix": [list(r) for r in sphere.matrix_world], "vertices": len(sphere.data.vertices),
                    "materials": [m.name for m in sphere.data.materials]}}
if result is not None:
    (material,) = result.data.materials
    principled = next(n for n in material.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
    report["result"] = {
        "matrix": [list(r) for r in result.matrix_world], "parent": result.parent and result.parent.name,
        "location": list(result.location), "rotation": list(result.rotation_euler), "scale": list(result.scale),
        "box": world_box(result), "vertices": len(result.data.vertices), "material": material.name,
        "base_color_from": upstream(principled.inputs["Base Color"]), "normal_from": upstream(principled.inputs["Normal"]),
        "images": sorted(i.name for i in bpy.data.images if i.size[0])}

# the live preview of that run (the modal operator's, drawn here directly): the preview.ply in Blender's frame
from text2mesh_blender import scene_io  # noqa: E402  (the installed add-on's module)

preview = scene_io.show_preview(Path(settings.run_dir), sphere, "Sphere (text2mesh preview)")
report["preview"] = {"box": world_box(preview), "colors": len(preview.data.color_attributes),
                     "collections": [c.name for c in preview.users_collection],
                     "original_collections": [c.name for c in sphere.users_collection]}
scene_io.remove_preview(preview.name)
report["preview"]["removed"] = "Sphere (text2mesh preview)" not in bpy.data.objects

# Resume of a finished run: nothing to resume, said in one report
try:
    bpy.ops.text2mesh.stylize(wait=True, resume=True)
    report["resume_finished"] = None
except RuntimeError as error:
    report["resume_finished"] = str(error)

# the empty prompt: the CLI refuses it, and the operator says so in one report
settings.prompt = ""
settings.regions[0].prompt = ""
objects = len(bpy.data.objects)
report["empty"] = dict(zip(("returned", "raised"), stylize()), status=settings.status,
                       run_dir=settings.run_dir, new_objects=len(bpy.data.objects) - objects)
with open(out, "w") as file:
    json.dump(report, file, indent=1)
