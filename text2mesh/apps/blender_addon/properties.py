"""The add-on's settings: its preferences, and the scene's ``scene.text2mesh`` the panel edits."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, CollectionProperty, EnumProperty, IntProperty, PointerProperty, StringProperty

ADDON = __package__
"""The add-on's module name (``text2mesh_blender``), under which Blender keeps its preferences."""


class Text2MeshPreferences(bpy.types.AddonPreferences):
    """Where the text2mesh command is and where its runs go."""

    bl_idname = ADDON

    executable: StringProperty(
        name="text2mesh executable", subtype="FILE_PATH", default="",
        description="The text2mesh console script (pip install text2mesh); empty: the text2mesh on PATH")
    data_folder: StringProperty(
        name="Runs folder", subtype="DIR_PATH", default="",
        description="Where each run gets its folder; empty: text2mesh-runs in Blender's user data folder "
        "(a temporary folder would be gone before a Resume)")

    def draw(self, context):
        self.layout.prop(self, "executable")
        self.layout.prop(self, "data_folder")


def preferences(context) -> Text2MeshPreferences:
    """This add-on's preferences."""
    return context.preferences.addons[ADDON].preferences


class Text2MeshRegion(bpy.types.PropertyGroup):
    """The prompt of one material's faces (``--region material:NAME PROMPT``); keyed by material name."""

    name: StringProperty(name="Material")
    prompt: StringProperty(name="Prompt", description="Style of this material's faces; empty: the main prompt's")


class Text2MeshSettings(bpy.types.PropertyGroup):
    """What the next run asks of the text2mesh command, and the state of the last one."""

    prompt: StringProperty(name="Prompt", description='Text the result should match, e.g. "a vase made of wicker"')
    iterations: IntProperty(name="Iterations", default=0, min=0, soft_max=3000,
                            description="Training iterations; 0: the command's default (1500) or the preset's")
    encoder: StringProperty(name="Encoder", default="ViT-B-32",
                            description="open_clip model name, or 'demo' (built-in, offline, colours and patterns)")
    preset: StringProperty(name="Preset", default="",
                           description="A reference demo's settings (text2mesh stylize --list-presets); "
                           "the panel's values override them")
    seed: IntProperty(name="Seed", default=0, min=0)
    texture: IntProperty(name="Texture", default=1024, min=16, soft_max=4096,
                         description="Side in texels of the baked texture maps of the result")
    material: EnumProperty(name="Material", default="diffuse",
                           items=[("diffuse", "Diffuse", "A colour under a fixed light (the reference)"),
                                  ("pbr", "PBR", "Base colour, roughness and metallic (relightable)")])
    extra: StringProperty(name="Extra flags", default="",
                          description="More stylize flags, as on a shell (e.g. --turntable-frames 0 --views 3)")
    regions: CollectionProperty(type=Text2MeshRegion)
    show_preview: BoolProperty(name="Live preview", default=True,
                               description="Show the run's preview mesh in the viewport as it trains")
    run_dir: StringProperty(name="Last run", subtype="DIR_PATH", default="")
    status: StringProperty(name="Status", default="", description="The last run's outcome, one line")

    def region_of(self, material_name: str):
        """The region entry of ``material_name``, or None."""
        return next((region for region in self.regions if region.name == material_name), None)


CLASSES = (Text2MeshPreferences, Text2MeshRegion, Text2MeshSettings)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.text2mesh = PointerProperty(type=Text2MeshSettings)


def unregister() -> None:
    del bpy.types.Scene.text2mesh
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
