"""``text2mesh.stylize``: export the active object, run the text2mesh command on it, import the result.

Without ``wait`` the operator is modal: a timer polls the child process, puts its progress in the status
bar and (optionally) replaces the live preview object; Esc (or the panel's Cancel) sends it SIGINT, so
the CLI saves its checkpoint and exits, and the panel's Resume runs ``stylize --resume`` on that folder.
With ``wait`` (or with no window, as under ``blender -b``) it blocks until the run ends.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import bpy
from bpy.props import BoolProperty, StringProperty

from . import runner, scene_io
from .properties import preferences

_ACTIVE: list = []
"""The run in progress (at most one per Blender session): a second would fight over the status bar."""


class _Job:
    """A started run and what its end needs: the object it is of and that object's matrix at export."""

    def __init__(self, run: runner.Run, object_name: str, matrix):
        self.run, self.object_name, self.matrix = run, object_name, matrix
        self.preview_name = f"{object_name} (text2mesh preview)"
        self.shown_iteration = None
        self.cancelled = False


def _run_folder(context, object_name: str) -> Path:
    """A new folder for a run of ``object_name`` under the preferences' runs folder."""
    base = bpy.path.abspath(preferences(context).data_folder)
    root = Path(base) if base else Path(bpy.utils.user_resource("DATAFILES", path="text2mesh-runs", create=True))
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", object_name).strip("_") or "object"
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for suffix in range(1000):
        folder = root / (f"{slug}-{stamp}" + (f"-{suffix}" if suffix else ""))
        if not folder.exists():
            folder.mkdir(parents=True)
            return folder
    raise runner.RunError(f"text2mesh: no free run folder name under {root}")


def _request(settings, obj, names: dict[int, str]) -> runner.Request:
    """The panel's settings, with the prompts of the material slots that have faces."""
    regions, covered = {}, True
    for index, usemtl in names.items():
        material = obj.material_slots[index].material if index < len(obj.material_slots) else None
        entry = settings.region_of(material.name) if material is not None else None
        if entry is not None and entry.prompt.strip():
            regions.setdefault(usemtl, entry.prompt.strip())  # two slots of one material: one part
        else:
            covered = False
    return runner.Request(prompt=settings.prompt, iterations=settings.iterations, encoder=settings.encoder.strip(),
                          preset=settings.preset.strip(), seed=settings.seed, texture=settings.texture,
                          material=settings.material, regions=list(regions.items()),
                          regions_cover_all=bool(regions) and covered, extra=settings.extra)


class TEXT2MESH_OT_stylize(bpy.types.Operator):
    """Stylize the active object with the text2mesh command; the result is a new object beside it"""

    bl_idname = "text2mesh.stylize"
    bl_label = "Stylize"

    wait: BoolProperty(name="Wait", default=False, options={"SKIP_SAVE"},
                       description="Block until the run ends (for scripts and blender -b)")
    resume: BoolProperty(name="Resume", default=False, options={"SKIP_SAVE"},
                         description="Continue the interrupted run in the scene's last run folder")

    @classmethod
    def poll(cls, context):
        return not _ACTIVE

    def invoke(self, context, event):
        return self.execute(context)

    def execute(self, context):
        settings = context.scene.text2mesh
        try:
            job = self._start(context, settings)
        except runner.RunError as error:
            return self._fail(settings, str(error))
        if self.wait or context.window is None:
            job.run.wait(on_status=print)
            return self._finish(context, job)
        _ACTIVE.append(job)
        context.window_manager.modal_handler_add(self)
        self._timer = context.window_manager.event_timer_add(0.5, window=context.window)
        return {"RUNNING_MODAL"}

    def _start(self, context, settings) -> _Job:
        executable = runner.find_executable(bpy.path.abspath(preferences(context).executable))
        if self.resume:
            run_dir = Path(bpy.path.abspath(settings.run_dir))
            if not runner.resumable(str(run_dir)):
                raise runner.RunError(f"text2mesh: no interrupted run to resume in {run_dir}")
            object_name, matrix = scene_io.load_placement(run_dir)
            return _Job(runner.Run(runner.resume_command(executable, run_dir), run_dir), object_name, matrix)
        obj = context.active_object
        if obj is None or obj.type != "MESH":
            raise runner.RunError("text2mesh: select a mesh object to stylize")
        depsgraph = context.evaluated_depsgraph_get()  # first: it brings matrix_world up to date too
        run_dir = _run_folder(context, obj.name)
        names = scene_io.export_object(obj, depsgraph, run_dir / runner.INPUT)
        scene_io.save_placement(run_dir, obj)
        command = runner.stylize_command(executable, _request(settings, obj, names), run_dir)
        settings.run_dir = str(run_dir)
        return _Job(runner.Run(command, run_dir), obj.name, obj.matrix_world.copy())

    def modal(self, context, event):
        job = _ACTIVE[0]
        if event.type == "ESC" and event.value == "PRESS" and not job.cancelled:
            cancel_active()
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if not job.run.finished():
            if context.workspace is not None:
                context.workspace.status_text_set(job.run.status() + ("  (stopping)" if job.cancelled else
                                                                      "  (Esc: stop, the checkpoint is kept)"))
            if context.scene.text2mesh.show_preview:
                self._update_preview(job)
            return {"PASS_THROUGH"}
        context.window_manager.event_timer_remove(self._timer)
        _ACTIVE.clear()
        if context.workspace is not None:
            context.workspace.status_text_set(None)
        return self._finish(context, job)

    @staticmethod
    def _update_preview(job: _Job) -> None:
        progress = runner.read_progress(job.run.run_dir)
        original = bpy.data.objects.get(job.object_name)
        if not progress or original is None or progress.get("iteration") == job.shown_iteration:
            return
        try:
            scene_io.show_preview(job.run.run_dir, original, job.preview_name)
            job.shown_iteration = progress.get("iteration")
        except (OSError, ValueError):  # the preview mesh is being replaced: the next tick reads it
            pass

    def _finish(self, context, job: _Job):
        settings = context.scene.text2mesh
        scene_io.remove_preview(job.preview_name)
        code, run_dir = job.run.process.returncode, job.run.run_dir
        if code == runner.INTERRUPTED:
            message = f"text2mesh: stopped; the checkpoint in {run_dir} is kept (Resume continues it)"
            settings.status = message
            self.report({"WARNING"}, message)
            return {"CANCELLED"}
        if code != 0:
            return self._fail(settings, job.run.error())
        original = bpy.data.objects.get(job.object_name)
        if original is None:
            return self._fail(settings, f"text2mesh: {job.object_name} is gone; the result is in {run_dir}")
        try:
            result = scene_io.import_result(run_dir / runner.TEXTURED, original, job.matrix)
        except (runner.RunError, RuntimeError) as error:
            return self._fail(settings, str(error).strip().splitlines()[-1])
        settings.status = f"text2mesh: made {result.name} ({run_dir})"
        self.report({"INFO"}, settings.status)
        return {"FINISHED"}

    def _fail(self, settings, message: str):
        settings.status = message
        self.report({"ERROR"}, message)
        return {"CANCELLED"}


def cancel_active() -> bool:
    """Ask the run in progress to stop (its checkpoint is kept); False when none runs."""
    if not _ACTIVE:
        return False
    _ACTIVE[0].cancelled = True
    _ACTIVE[0].run.cancel()
    return True


class TEXT2MESH_OT_cancel(bpy.types.Operator):
    """Stop the run in progress at its next safe point; its checkpoint is kept for Resume"""

    bl_idname = "text2mesh.cancel"
    bl_label = "Cancel"

    @classmethod
    def poll(cls, context):
        return bool(_ACTIVE)

    def execute(self, context):
        cancel_active()
        return {"FINISHED"}


class TEXT2MESH_OT_region_add(bpy.types.Operator):
    """Give this material's faces a prompt of their own"""

    bl_idname = "text2mesh.region_add"
    bl_label = "Add a prompt"
    bl_options = {"INTERNAL", "UNDO"}

    material: StringProperty()

    def execute(self, context):
        settings = context.scene.text2mesh
        if settings.region_of(self.material) is None:
            settings.regions.add().name = self.material
        return {"FINISHED"}


@bpy.app.handlers.persistent
def _stop_on_load(*_) -> None:
    """Opening another file drops the modal operator: stop its run (checkpointed, resumable) and forget it,
    or no run could start again in this session."""
    cancel_active()
    _ACTIVE.clear()


CLASSES = (TEXT2MESH_OT_stylize, TEXT2MESH_OT_cancel, TEXT2MESH_OT_region_add)


def register() -> None:
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.app.handlers.load_pre.append(_stop_on_load)


def unregister() -> None:
    if _stop_on_load in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_stop_on_load)
    _stop_on_load()  # a run left behind would write into a folder no one imports from
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
