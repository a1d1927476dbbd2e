"""Blender objects to the run's files and back: the exported OBJ, the imported result, the live preview.

Axes: the object is written in world space (modifiers applied) as a Y-up OBJ, Blender ``(x, y, z)`` as
``(x, z, -y)``, which is what Blender's own OBJ exporters write by default. The CLI is told ``--up y``,
so its camera's up is Blender's +Z, and it writes the result in that same frame; the glTF importer
turns glTF's Y-up back into Z-up, so the textured GLB lands where the original stands. The imported
mesh is then moved into the original's local frame and given the original's transform (parent and
matrix), so it has the same transform values and sits in the same place.
"""

from __future__ import annotations

import json
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

from . import runner

# The CLI's file frame (Y-up) -> Blender's (Z-up): (x, y, z) -> (x, -z, y); its inverse exports.
FILE_TO_BLENDER = Matrix(((1, 0, 0, 0), (0, 0, -1, 0), (0, 1, 0, 0), (0, 0, 0, 1)))


def usemtl_name(slot_index: int, material) -> str:
    """The ``usemtl`` name a material slot's faces get: the material's name with its runs of blanks made
    one space (the CLI's OBJ reader reads names that way), or ``slot N`` for a slot without one."""
    name = " ".join(material.name.split()) if material is not None else ""
    return name or f"slot {slot_index + 1}"


def export_object(obj, depsgraph, path: Path) -> dict[int, str]:
    """Write ``obj`` as evaluated (modifiers applied) in world space to the OBJ file ``path``.

    Faces are grouped by material slot under ``usemtl`` lines, which the CLI reads as the parts
    ``material:NAME``. Returns the usemtl name of each slot index that has faces.
    """
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        mesh.transform(obj.matrix_world)
        positions = np.empty(len(mesh.vertices) * 3, dtype=np.float64)
        mesh.vertices.foreach_get("co", positions)
        positions = positions.reshape(-1, 3)
        starts = np.empty(len(mesh.polygons), dtype=np.int64)
        counts = np.empty(len(mesh.polygons), dtype=np.int64)
        slots = np.empty(len(mesh.polygons), dtype=np.int64)
        corners = np.empty(len(mesh.loops), dtype=np.int64)
        mesh.polygons.foreach_get("loop_start", starts)
        mesh.polygons.foreach_get("loop_total", counts)
        mesh.polygons.foreach_get("material_index", slots)
        mesh.loops.foreach_get("vertex_index", corners)
    finally:
        evaluated.to_mesh_clear()
    if not len(starts):
        raise runner.RunError(f"text2mesh: {obj.name} has no faces to stylize")
    flipped = obj.matrix_world.determinant() < 0  # a mirroring transform turns faces inside out: undo it
    materials = [slot.material for slot in obj.material_slots]
    names = {}
    lines = ["# written by the text2mesh Blender add-on: world space, Y-up"]
    lines += [f"v {x:.7g} {z:.7g} {-y:.7g}" for x, y, z in positions]
    for slot in np.unique(slots):
        index = int(slot)
        names[index] = usemtl_name(index, materials[index] if index < len(materials) else None)
        lines.append(f"usemtl {names[index]}")
        for face in np.flatnonzero(slots == slot):
            ring = corners[starts[face]:starts[face] + counts[face]] + 1
            lines.append("f " + " ".join(map(str, ring[::-1] if flipped else ring)))
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return names


def save_placement(run_dir: Path, obj) -> None:
    """Record which object the run is of and its world matrix at export, for the import after a resume."""
    matrix = [list(row) for row in obj.matrix_world]
    (run_dir / runner.PLACEMENT).write_text(json.dumps({"object": obj.name, "matrix_world": matrix}))


def load_placement(run_dir: Path) -> tuple[str, Matrix]:
    """The object name and world matrix :func:`save_placement` recorded."""
    try:
        placement = json.loads((run_dir / runner.PLACEMENT).read_text())
        return placement["object"], Matrix(placement["matrix_world"])
    except (OSError, ValueError, KeyError) as error:
        raise runner.RunError(f"text2mesh: {run_dir} is not a run of this add-on ({error})") from None


def _restore_numpy_bool() -> None:
    """Debian 12's Blender 3.4 glTF importer names ``numpy.bool``, which numpy 1.24 removed: give it the
    builtin it means, so the import works with that numpy (a newer Blender never reaches for it)."""
    if not hasattr(np, "bool"):
        np.bool = bool


def import_result(glb: Path, original, exported_matrix: Matrix):
    """Import the run's textured GLB as a new object "NAME (text2mesh)" in ``original``'s place.

    Args:
        glb: the run's mesh_textured.glb (world space at export, in the CLI's Y-up frame).
        original: the stylized object; only read.
        exported_matrix: ``original``'s world matrix when it was exported.

    Returns:
        The new object, with the original's parent and transform and the imported textured material.
    """
    _restore_numpy_bool()
    before = set(bpy.data.objects)
    bpy.ops.import_scene.gltf(filepath=str(glb))
    added = [obj for obj in bpy.data.objects if obj not in before]
    meshes = [obj for obj in added if obj.type == "MESH"]
    if len(meshes) != 1:
        raise runner.RunError(f"text2mesh: {glb} imported as {len(meshes)} meshes, not one")
    result = meshes[0]
    name = f"{original.name} (text2mesh)"
    result.name = result.data.name = name
    for material in result.data.materials:
        if material is not None:
            material.name = name
    world = result.matrix_world.copy()  # identity for the CLI's GLB, whose node has no transform
    for obj in added:  # an importer's empty parent (none for this GLB) would hold the transform instead
        if obj is not result:
            bpy.data.objects.remove(obj)
    try:
        to_local = exported_matrix.inverted()
    except ValueError:  # a zero scale: no local frame to move into; keep it in world space
        result.matrix_world = world
        return result
    result.data.transform(to_local @ world)
    result.parent = original.parent
    result.matrix_parent_inverse = original.matrix_parent_inverse.copy()
    result.rotation_mode = original.rotation_mode
    result.matrix_basis = original.matrix_basis.copy()
    return result


def show_preview(run_dir: Path, original, name: str):
    """Replace the mesh of the preview object ``name`` by the run's preview.ply (vertex colours shown
    in Solid mode's Attribute colour), creating the object beside ``original`` the first time."""
    positions, triangles, colors = runner.read_ply(run_dir / runner.PREVIEW_MESH)
    mesh = bpy.data.meshes.new(name)
    # from_pydata, not foreach_set on polygons: Blender 4 made a polygon's loop_total read-only
    mesh.from_pydata(positions.tolist(), [], triangles.tolist())
    if colors is not None:
        attribute = mesh.color_attributes.new("Col", "FLOAT_COLOR", "POINT")
        rgba = np.concatenate([colors, np.ones((len(colors), 1))], axis=1).astype(np.float32)
        attribute.data.foreach_set("color", rgba.ravel())
    mesh.update()
    preview = bpy.data.objects.get(name)
    if preview is None:
        preview = bpy.data.objects.new(name, mesh)
        for collection in original.users_collection:
            collection.objects.link(preview)
    else:
        old, preview.data = preview.data, mesh
        bpy.data.meshes.remove(old)
    preview.matrix_world = FILE_TO_BLENDER
    return preview


def remove_preview(name: str) -> None:
    """Remove the preview object ``name`` and its mesh, if there is one."""
    preview = bpy.data.objects.get(name)
    if preview is not None:
        mesh = preview.data
        bpy.data.objects.remove(preview)
        if mesh.users == 0:
            bpy.data.meshes.remove(mesh)
