"""The Open3D window: the keys, the live preview of ``--follow``, and its screenshots."""

from __future__ import annotations

import math
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from text2mesh.errors import ConfigError, Text2MeshError
from text2mesh.io import load_mesh
from text2mesh.io.files import load_vertex_material
from text2mesh.io.colors import GRAY
from text2mesh.io.images import save_png
from text2mesh.pipeline.anchor.report import check_output_path
from text2mesh.pipeline.field.network import uniform_material
from text2mesh.pipeline.viewer.follow import POLL_S, PreviewFollower
from text2mesh.pipeline.viewer.scene import lit_colors, load_scene, o3d_mesh, read_textured, textured_o3d, view_pose
from text2mesh.pipeline.viewer.target import DEFAULT_VIEW, ViewOptions, ViewTarget, display_available

__all__ = ["ViewerWindow", "show", "window_screenshot"]

_KEY_HELP = ("keys: C colour/gray geometry, O original mesh side by side, T texture/vertex colours, "
             "L turn the light (a pbr result), Q or Esc quit")
LIGHT_STEP = 30.0
"""Degrees key L turns a pbr result's light rig about the view's vertical axis."""
_FRAME_KEY_HELP = "keys: N next frame, B previous frame, C colour/gray geometry, Q or Esc quit"


class ViewerWindow:
    """An Open3D window on a scene, with the colour and original-mesh toggles the keys drive.

    Args:
        target: the meshes to show.
        options: starting colour mode, original mesh on/off, window size.

    Raises:
        Text2MeshError: no display, or Open3D cannot open a window on it.
    """

    def __init__(self, target: ViewTarget, options: ViewOptions) -> None:
        # deferred: Open3D takes about 2 s to import; only FBX files and the viewer need it
        import open3d as o3d

        if options.follow and target.run_folder is None:
            raise ConfigError("--follow reloads a stylize run folder's live preview; give a run folder, not a file")
        if not display_available():
            raise Text2MeshError(
                "no display available (DISPLAY is unset or unreachable): pass --screenshot FILE.png to render offscreen"
            )
        self._scene = load_scene(target)
        self._frames, self._up = target.frames, target.up
        self.frame = target.frames.index(target.mesh_path) if target.frames else 0
        self.gray = options.gray
        self.light_turn = 0.0
        self.original_shown = False
        self.textured = False
        self._textured_path, self._textured_mesh = target.textured_path, None
        self._follower: PreviewFollower | None = None
        self._polled = 0.0
        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
        self._runtime = _private_runtime_dir()
        self._window = o3d.visualization.VisualizerWithKeyCallback()
        width, height = options.size
        if not self._window.create_window("text2mesh", width=width, height=height, visible=True):
            raise Text2MeshError("Open3D could not open a window on this display; use --screenshot FILE.png")
        # lit as the renderer lights it (_relight), not by the window's own lights: it looks as --screenshot renders
        self._window.get_render_option().light_on = False
        self._lit_from, self._view_angles, self._size = None, target.anchor or DEFAULT_VIEW, (width, height)
        self._window.add_geometry(self._scene.result)
        if options.show_original:
            self.toggle_original()
        if options.textured:
            self.toggle_texture()
        self._place_camera()
        self._relight(force=True)
        self._window.register_animation_callback(lambda _: self._relight())  # the user turned the view
        self._window.register_key_callback(ord("C"), lambda _: self.toggle_colors())
        self._window.register_key_callback(ord("O"), lambda _: self.toggle_original())
        self._window.register_key_callback(ord("N"), lambda _: self.step_frame(1))
        self._window.register_key_callback(ord("B"), lambda _: self.step_frame(-1))
        self._window.register_key_callback(ord("T"), lambda _: self.toggle_texture())
        self._window.register_key_callback(ord("L"), lambda _: self.turn_light(LIGHT_STEP))
        if options.follow:
            self._follower = PreviewFollower(target.run_folder)

    def _relight(self, force: bool = False) -> bool:
        """Colour the meshes with the renderer's light for the current camera (it moves with the view, as
        the stylize camera's light does); only when the camera moved, unless ``force``. True when it did."""
        import open3d as o3d  # deferred: about 2 s to import (loaded by the window already)

        extrinsic = np.asarray(self._window.get_view_control().convert_to_pinhole_camera_parameters().extrinsic)
        if not force and self._lit_from is not None and np.array_equal(extrinsic, self._lit_from):
            return False
        self._lit_from = extrinsic
        flip = np.diag([1.0, -1.0, -1.0])  # Open3D's pinhole view axes (y down, looking down +z) to OpenGL's
        rotation, translation = flip @ extrinsic[:3, :3], flip @ extrinsic[:3, 3]
        shown = (GRAY, None) if self.gray else (self._scene.colors, self._scene.material)
        parts = [(self._scene.result, *shown)]
        if self._scene.original is not None:  # beside a material, the original in the field's starting one
            start = None if shown[1] is None else uniform_material(len(self._scene.original.vertices))
            parts.append((self._scene.original, GRAY, None if start is None else (start.roughness, start.metallic)))
        for mesh, albedo, material in parts:
            mesh.vertex_colors = o3d.utility.Vector3dVector(
                lit_colors(mesh, albedo, rotation, translation, material, self.light_turn))
            self._window.update_geometry(mesh)
        return True

    def turn_light(self, degrees: float) -> bool:
        """Turn a pbr result's lights about the view's vertical axis (key L); False for a diffuse result,
        whose light is the reference's, fixed to the view."""
        if self._scene.material is None:
            print("the light turns for a --material pbr result only; this one has the reference's fixed light")
            return False
        self.light_turn = (self.light_turn + degrees) % 360
        print(f"light turned {self.light_turn:.0f} degrees about the view's vertical", flush=True)
        self._relight(force=True)
        return True

    def _place_camera(self) -> None:
        """The stylize loop's camera at the view's angles on the shown meshes framed as the offscreen
        screenshot frames them (:func:`fit_in_view`), so the window opens on what ``--screenshot``
        renders without a display."""
        import open3d as o3d

        parts = [self._scene.result] + ([self._scene.original] if self.original_shown else [])
        pose = view_pose(np.concatenate([np.asarray(part.vertices) for part in parts]), self._view_angles)
        rotation = np.diag([1.0, -1.0, -1.0]) @ pose.rotation  # OpenGL's view axes to Open3D's pinhole ones
        extrinsic = np.eye(4)
        extrinsic[:3, :3], extrinsic[:3, 3] = rotation, -rotation @ pose.eye
        width, height = self._size
        focal = max(width, height) / 2 / math.tan(pose.fov / 2)  # the offscreen render's square
        parameters = o3d.camera.PinholeCameraParameters()
        parameters.intrinsic = o3d.camera.PinholeCameraIntrinsic(width, height, focal, focal, width / 2 - 0.5,
                                                                 height / 2 - 0.5)
        parameters.extrinsic = extrinsic
        self._window.get_view_control().convert_from_pinhole_camera_parameters(parameters, allow_arbitrary=True)

    @property
    def has_original(self) -> bool:
        return self._scene.original is not None

    def toggle_colors(self) -> bool:
        """Switch between the vertex colours and plain gray geometry (key C)."""
        self.gray = not self.gray
        self._relight(force=True)
        self._window.update_geometry(self._scene.result)
        return True

    def toggle_texture(self) -> bool:
        """Switch between the vertex-coloured result and its textured copy (key T); False without one."""
        if self._textured_path is None:
            print("no textured copy to show: bake the run (cli.py bake RUN, or stylize --texture SIZE)")
            return False
        if self._textured_mesh is None:
            self._textured_mesh = textured_o3d(read_textured(self._textured_path, self._up))
        self.textured = not self.textured
        shown, hidden = ((self._textured_mesh, self._scene.result) if self.textured
                         else (self._scene.result, self._textured_mesh))
        self._window.remove_geometry(hidden, reset_bounding_box=False)
        self._window.add_geometry(shown, reset_bounding_box=False)
        return True

    def toggle_original(self) -> bool:
        """Show or hide the original mesh beside the result (key O); False when there is none."""
        if self._scene.original is None:
            print("no original mesh to show: view a stylize output folder whose config.json names it")
            return False
        self.original_shown = not self.original_shown
        if self.original_shown:
            self._window.add_geometry(self._scene.original, reset_bounding_box=True)
        else:
            self._window.remove_geometry(self._scene.original, reset_bounding_box=True)
        self._place_camera()  # both framed, as the offscreen screenshot frames them
        self._relight(force=True)
        return True

    def step_frame(self, delta: int) -> bool:
        """Show the next (``delta`` 1, key N) or previous (-1, key B) morph frame, wrapping around;
        False when the view is not of a morph folder."""
        if not self._frames:
            print("no frames to step through: view a morph folder")
            return False
        self.frame = (self.frame + delta) % len(self._frames)
        self._show_mesh(self._frames[self.frame])
        print(f"frame {self.frame} of {len(self._frames) - 1}", flush=True)
        return True

    def _show_mesh(self, path: Path) -> None:
        """Put the mesh of ``path`` in place of the result (a morph frame, a new preview); the camera stays."""
        loaded = load_mesh(path, frame=None, up=self._up)
        shown, self._scene.material = o3d_mesh(loaded), load_vertex_material(path, loaded)
        result = self._scene.result
        result.vertices, result.vertex_normals = shown.vertices, shown.vertex_normals
        result.triangles, result.triangle_normals = shown.triangles, shown.triangle_normals
        self._scene.colors = (np.asarray(shown.vertex_colors).copy() if shown.has_vertex_colors()
                              else np.full((len(shown.vertices), 3), GRAY))
        self._relight(force=True)
        self._window.update_geometry(result)

    def follow_step(self) -> bool:
        """Show the run's preview again if ``preview.json`` changed since it was last read (the camera
        stays as the user set it) and print what it shows; True when it reloaded."""
        preview = None if self._follower is None else self._follower.poll()
        if preview is None:
            return False
        self._show_mesh(preview.mesh_path)
        print(preview.line, flush=True)
        return True

    def _poll_preview(self) -> bool:
        now = time.monotonic()
        if now - self._polled < POLL_S:  # the window redraws far more often than a run writes
            return False
        self._polled = now
        return self.follow_step()

    def _frame(self) -> bool:
        """Handle the window's events (keys, mouse), reload a followed preview that changed, draw;
        False once the window was closed."""
        alive = self._window.poll_events()
        if self._follower is not None:
            self._poll_preview()
        self._relight()
        self._window.update_renderer()
        return alive

    def capture(self) -> np.ndarray:
        """Draw one frame and return it: [H, W, 3] float32 in [0, 1]."""
        self._frame()
        return np.asarray(self._window.capture_screen_float_buffer(do_render=True), dtype=np.float32)

    def run(self) -> None:
        """Hand control to the user until the window is closed."""
        print(_FRAME_KEY_HELP if self._frames else _KEY_HELP, flush=True)
        if self._follower is None:
            self._window.run()
            return
        print(f"following {self._follower.folder}: the view reloads as the run writes its preview", flush=True)
        while self._frame():
            time.sleep(1 / 60)  # the events and redraws of a 60 Hz window, without spinning a core

    def close(self) -> None:
        self._window.destroy_window()
        if self._runtime is not None:
            shutil.rmtree(self._runtime, ignore_errors=True)


def _private_runtime_dir() -> str | None:
    """Give the window's libraries a valid ``XDG_RUNTIME_DIR`` when the session has none (a bare X
    server, ``ssh -X``), a private folder of ours: without one they print an error line. Returns it,
    None when the session's own is used."""
    current = os.environ.get("XDG_RUNTIME_DIR")
    if current and Path(current).is_dir() and os.access(current, os.W_OK | os.X_OK):
        return None
    os.environ["XDG_RUNTIME_DIR"] = tempfile.mkdtemp(prefix="text2mesh-runtime-")  # mode 0700
    return os.environ["XDG_RUNTIME_DIR"]


def show(target: ViewTarget, options: ViewOptions) -> None:
    """Open the interactive window and block until it is closed.

    Args:
        target: the meshes to show.
        options: starting colour mode, original mesh on/off and window size.

    Raises:
        Text2MeshError: no display, or the window cannot be opened.
    """
    window = ViewerWindow(target, options)
    try:
        window.run()
    finally:
        window.close()


def window_screenshot(target: ViewTarget, options: ViewOptions, path) -> Path:
    """Open the real window on the current display, draw one frame, save it as PNG and close.

    Args:
        target: the meshes to show.
        options: colour mode, original mesh on/off, window size.
        path: the .png file to write.
    """
    path = check_output_path(path, (".png",), "--screenshot")
    window = ViewerWindow(target, options)
    try:
        image = window.capture()
    finally:
        window.close()
    return save_png(path, image)
