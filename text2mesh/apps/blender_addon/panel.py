"""The sidebar panel: 3D viewport > Sidebar (N) > text2mesh."""

from __future__ import annotations

import bpy

from . import runner
from .operator import _ACTIVE


class VIEW3D_PT_text2mesh(bpy.types.Panel):
    """The run's settings, a prompt per material slot of the active object, and the run's buttons."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "text2mesh"
    bl_label = "text2mesh"

    def draw(self, context):
        layout = self.layout
        layout.use_property_split, layout.use_property_decorate = True, False  # labels in a column: the sidebar is narrow
        settings = context.scene.text2mesh
        layout.prop(settings, "prompt")
        column = layout.column(align=True)
        for name in ("iterations", "encoder", "preset", "seed", "texture"):
            column.prop(settings, name)
        layout.prop(settings, "material", expand=True)
        layout.prop(settings, "extra")
        self._draw_regions(layout, context.active_object, settings)
        layout.prop(settings, "show_preview")
        row = layout.row(align=True)
        if _ACTIVE:
            row.operator("text2mesh.cancel", icon="CANCEL")
        else:
            row.operator("text2mesh.stylize", icon="SHADERFX")
            if runner.resumable(bpy.path.abspath(settings.run_dir)):
                row.operator("text2mesh.stylize", text="Resume", icon="PLAY").resume = True
        if settings.status:
            layout.label(text=settings.status)

    @staticmethod
    def _draw_regions(layout, obj, settings) -> None:
        """A prompt field per material of the active object (empty: those faces take the main prompt)."""
        materials = [slot.material for slot in obj.material_slots if slot.material] if obj else []
        if not materials:
            return
        box = layout.box()
        box.label(text="Material prompts")
        for material in dict.fromkeys(materials):  # a material in two slots is one part
            entry = settings.region_of(material.name)
            if entry is None:
                box.operator("text2mesh.region_add", text=material.name, icon="ADD").material = material.name
            else:
                box.prop(entry, "prompt", text=material.name)


def register() -> None:
    bpy.utils.register_class(VIEW3D_PT_text2mesh)


def unregister() -> None:
    bpy.utils.unregister_class(VIEW3D_PT_text2mesh)
