"""Look at a stylized result: an Open3D window, or an offscreen screenshot without a display.

``PATH`` is a stylize output folder (its ``mesh.ply``; the input mesh named by its
``config.json``), a morph folder (its frames, stepped through with ``N`` and ``B``) or any mesh
file. In the window, keys switch between the stylized colours and
plain gray geometry (``C``), show the original mesh beside the result (``O``) and switch to the
textured copy (``T``, ``mesh_textured.obj`` of a run baked with ``--texture``). Without a
display, a screenshot is rendered by Open3D raycasting, which needs no window system at all.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import dataclasses
import json
import os
import sys
from pathlib import Path

import numpy as np
import torch

from text2mesh.errors import ConfigError, MeshError, Text2MeshError
from text2mesh.io import load_mesh
from text2mesh.io.colors import GRAY
from text2mesh.io.formats import file_up
from text2mesh.io.images import save_png, to_uint8
from text2mesh.io.mesh import UP_AXES, check_up, up_rotation
from text2mesh.pipeline.anchor.report import check_output_path
from text2mesh.pipeline.anchor.search import candidate_cameras
from text2mesh.pipeline.morph import morph_frames
from text2mesh.pipeline.render.cameras import fit_in_view, view_direction
from text2mesh.pipeline.render.raycast import raycast_fragments, raycast_render
from text2mesh.pipeline.run.files import FILE_NAMES, MORPH_FILES, TEXTURE_FILES
from text2mesh.pipeline.run.record import RunRecord

__all__ = [
    "ViewTarget",
    "ViewOptions",
    "resolve_target",
    "display_available",
    "ViewerWindow",
    "show",
    "window_screenshot",
    "offscreen_screenshot",
]

_KEY_HELP = "keys: C colour/gray geometry, O original mesh side by side, T texture/vertex colours, Q or Esc quit"
_FRAME_KEY_HELP = "keys: N next frame, B previous frame, C colour/gray geometry, Q or Esc quit"


@dataclasses.dataclass(frozen=True)
class ViewTarget:
    """What to show.

    Attributes:
        mesh_path: the stylized (or any) mesh file.
        original_path: the unstylized input mesh, when known and present; else None.
        anchor: (azimuth, elevation) in degrees of the run's anchor view, when known; views open there.
        frames: the frames of a morph folder, in order (``mesh_path`` is the one shown first).
        textured_path: the run's textured copy (``mesh_textured.obj``), when it was baked.
        up: the files' up axis, shown upwards (+y in the window, as the stylize camera sees it).
    """

    mesh_path: Path
    original_path: Path | None
    anchor: tuple[float, float] | None = None
    frames: tuple[Path, ...] = ()
    textured_path: Path | None = None
    up: str = "+y"


@dataclasses.dataclass(frozen=True)
class ViewOptions:
    """How to show it.

    Attributes:
        gray: start with plain gray geometry instead of the vertex colours.
        show_original: start with the original mesh beside the result.
        textured: start with the textured copy instead of the vertex colours.
        size: (width, height) of the window or screenshot in pixels.
    """

    gray: bool = False
    show_original: bool = False
    textured: bool = False
    size: tuple[int, int] = (960, 720)

    def __post_init__(self) -> None:
        width, height = self.size
        if not (16 <= width <= 8192 and 16 <= height <= 8192):
            raise ConfigError(f"--size must be between 16 and 8192 pixels per side, got {width} {height}")


def _original_mesh(folder: Path, mesh: str | None) -> Path | None:
    if not isinstance(mesh, str) or not mesh:
        return None
    # A relative path was given relative to where stylize ran; try there and next to the folder.
    for candidate in (Path(mesh), folder / mesh, folder.parent / mesh):
        if candidate.is_file():
            return candidate
    return None


def _up_from_config(config: dict) -> str:
    up = config.get("up")
    return up if isinstance(up, str) and up in UP_AXES else "+y"


def _morph_target(path: Path, frame: int) -> ViewTarget:
    frames = tuple(morph_frames(path))  # checks the record
    record = json.loads((path / MORPH_FILES["record"]).read_text(encoding="utf-8"))
    missing = [f.name for f in frames if not f.is_file()]
    if missing:
        raise MeshError(f"{path} lacks {missing[0]} of its {len(frames)} frames; make the morph again")
    if not 0 <= frame < len(frames):
        raise ConfigError(f"--frame {frame}: {path} has frames 0 to {len(frames) - 1}")
    anchor = record.get("anchor")
    anchor = (float(anchor[0]), float(anchor[1])) if isinstance(anchor, list) and len(anchor) == 2 else None
    return ViewTarget(frames[frame], None, anchor, frames, up=_up_from_config(record))


def resolve_target(path, frame: int = 0, up: str | None = None) -> ViewTarget:
    """Find the mesh to show (and its original, or a morph's frames) from a folder or a mesh file path.

    Args:
        path: a stylize output folder holding ``mesh.ply``, a morph folder or a mesh file.
        frame: the morph frame shown first.
        up: the up axis of the files; default: the run's (recorded in its config.json), or for a
            mesh file its format's convention (+z for STL and 3MF, +y otherwise).

    Raises:
        MeshError: the path does not exist or the folder holds no ``mesh.ply`` and no morph.
        ConfigError: ``frame`` given for something other than a morph, or out of its range.
    """
    path = Path(path)
    if up is not None:
        return dataclasses.replace(resolve_target(path, frame), up=check_up(up))
    if path.is_dir() and (path / MORPH_FILES["record"]).is_file():
        return _morph_target(path, frame)
    if frame != 0:
        raise ConfigError(f"--frame is for a morph folder; {path} is not one")
    if path.is_dir():
        mesh_path = path / FILE_NAMES["ply"]
        if not mesh_path.is_file():
            raise MeshError(f"{path} has no mesh.ply: give a stylize output folder or a mesh file")
        record = RunRecord.read(path, fix="remove or fix it")  # None: a folder with only a mesh.ply
        textured = path / TEXTURE_FILES["obj"] if (path / TEXTURE_FILES["obj"]).is_file() else None
        if record is None:
            return ViewTarget(mesh_path, None, None, textured_path=textured)
        return ViewTarget(mesh_path, _original_mesh(path, record.config.mesh), record.anchor, textured_path=textured,
                          up=record.up)
    if not path.is_file():
        raise MeshError(f"{path} does not exist: give a stylize output folder or a mesh file")
    return ViewTarget(path, None, up=file_up(path))


def display_available() -> bool:
    """Whether a window can be opened: on Linux an X server must answer on $DISPLAY."""
    if not sys.platform.startswith("linux"):
        return True
    if not os.environ.get("DISPLAY"):
        return False
    library = ctypes.util.find_library("X11")
    if library is None:
        return True  # cannot ask without Xlib; let the window system decide
    xlib = ctypes.CDLL(library)
    xlib.XOpenDisplay.restype = ctypes.c_void_p
    xlib.XOpenDisplay.argtypes = [ctypes.c_char_p]
    xlib.XCloseDisplay.argtypes = [ctypes.c_void_p]
    connection = xlib.XOpenDisplay(None)
    if not connection:
        return False
    xlib.XCloseDisplay(connection)
    return True


@dataclasses.dataclass
class _Scene:
    """The Open3D geometry of a view: the result, its colours, and the original beside it."""

    result: object  # open3d.geometry.TriangleMesh
    colors: np.ndarray  # [V, 3] float64, the result's own vertex colours (gray when it has none)
    original: object | None  # open3d.geometry.TriangleMesh placed to the right of the result


def _read_o3d_mesh(path: Path, up: str):
    """The file through the project's reader (same formats, repairs and errors), in its own frame
    turned so that ``up`` points along +y."""
    # deferred: Open3D takes about 2 s to import; only FBX files and the viewer need it
    import open3d as o3d

    mesh = load_mesh(path, frame=None, up=up)
    shown = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.asarray(mesh.vertices, np.float64)),
        o3d.utility.Vector3iVector(np.asarray(mesh.faces, np.int32)),
    )
    shown.vertex_normals = o3d.utility.Vector3dVector(np.asarray(mesh.normals, np.float64))
    if mesh.colors is not None:
        shown.vertex_colors = o3d.utility.Vector3dVector(np.asarray(mesh.colors, np.float64))
    return shown


@dataclasses.dataclass
class _Textured:
    """A textured copy: arrays in its file's frame, glTF UVs (v down) per corner, the base colour image."""

    vertices: np.ndarray  # [V, 3]
    faces: np.ndarray  # [F, 3]
    corner_uvs: np.ndarray  # [F, 3, 2]
    texture: np.ndarray  # [H, W, 3] float32 in [0, 1]


def _read_textured(path: Path, up: str) -> _Textured:
    # deferred: trimesh reads the OBJ with its material; only the textured view needs it
    import trimesh

    try:
        loaded = trimesh.load(path, force="mesh", process=False, maintain_order=True)
        image = loaded.visual.material.image
    except (OSError, ValueError, AttributeError) as error:
        raise MeshError(f"{path} is not a readable textured mesh ({error}); bake the run again") from None
    if image is None:
        raise MeshError(f"{path} names no readable texture image; bake the run again")
    uv = np.asarray(loaded.visual.uv, dtype=np.float64)
    flipped = np.column_stack([uv[:, 0], 1 - uv[:, 1]])  # OBJ's v grows upwards
    faces = np.asarray(loaded.faces, dtype=np.int64)
    texture = np.asarray(image.convert("RGB"), dtype=np.float32) / 255
    vertices = np.asarray(loaded.vertices, dtype=np.float64) @ up_rotation(up).T
    return _Textured(vertices, faces, flipped[faces], texture)


def _textured_o3d(textured: _Textured):
    # deferred: Open3D takes about 2 s to import; only FBX files and the viewer need it
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(textured.vertices),
                                     o3d.utility.Vector3iVector(textured.faces.astype(np.int32)))
    mesh.compute_vertex_normals()
    mesh.triangle_uvs = o3d.utility.Vector2dVector(textured.corner_uvs.reshape(-1, 2))
    mesh.triangle_material_ids = o3d.utility.IntVector(np.zeros(len(textured.faces), dtype=np.int32))
    mesh.textures = [o3d.geometry.Image(np.ascontiguousarray(to_uint8(textured.texture)))]
    return mesh


def _sample(texture: np.ndarray, uvs: np.ndarray) -> np.ndarray:
    """Bilinear samples ``[N, 3]`` of ``[H, W, 3]`` at glTF UVs ``[N, 2]`` (texel centres at (i + 0.5) / size)."""
    image = torch.from_numpy(texture).permute(2, 0, 1)[None]
    grid = torch.from_numpy(uvs * 2 - 1).float()[None, None]
    return torch.nn.functional.grid_sample(image, grid, mode="bilinear", align_corners=False)[0, :, 0].T.numpy()


def _load_scene(target: ViewTarget) -> _Scene:
    result = _read_o3d_mesh(target.mesh_path, target.up)
    if result.has_vertex_colors():
        colors = np.asarray(result.vertex_colors).copy()
    else:
        colors = np.full((len(result.vertices), 3), GRAY)
    original = None
    if target.original_path is not None:
        original = _read_o3d_mesh(target.original_path, target.up)
        original.paint_uniform_color([GRAY] * 3)
        low, high = result.get_min_bound(), result.get_max_bound()
        gap = 0.15 * float(np.max(high - low))
        shift = high[0] + gap - original.get_min_bound()[0]
        original.translate([shift, low[1] - original.get_min_bound()[1], 0.0])
    return _Scene(result, colors, original)


def _paint(scene: _Scene, gray: bool) -> None:
    # deferred: Open3D takes about 2 s to import; only FBX files and the viewer need it
    import open3d as o3d

    shown = np.full_like(scene.colors, GRAY) if gray else scene.colors
    scene.result.vertex_colors = o3d.utility.Vector3dVector(shown)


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

        if not display_available():
            raise Text2MeshError(
                "no display available (DISPLAY is unset or unreachable): pass --screenshot FILE.png to render offscreen"
            )
        self._scene = _load_scene(target)
        self._frames, self._up = target.frames, target.up
        self.frame = target.frames.index(target.mesh_path) if target.frames else 0
        self.gray = options.gray
        self.original_shown = False
        self.textured = False
        self._textured_path, self._textured_mesh = target.textured_path, None
        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
        self._window = o3d.visualization.VisualizerWithKeyCallback()
        width, height = options.size
        if not self._window.create_window("text2mesh", width=width, height=height, visible=True):
            raise Text2MeshError("Open3D could not open a window on this display; use --screenshot FILE.png")
        _paint(self._scene, self.gray)
        self._window.add_geometry(self._scene.result)
        if options.show_original:
            self.toggle_original()
        if options.textured:
            self.toggle_texture()
        if target.anchor is not None:
            self._look_from(*target.anchor)
        self._window.register_key_callback(ord("C"), lambda _: self.toggle_colors())
        self._window.register_key_callback(ord("O"), lambda _: self.toggle_original())
        self._window.register_key_callback(ord("N"), lambda _: self.step_frame(1))
        self._window.register_key_callback(ord("B"), lambda _: self.step_frame(-1))
        self._window.register_key_callback(ord("T"), lambda _: self.toggle_texture())

    def _look_from(self, azimuth: float, elevation: float) -> None:
        """Turn the camera to the direction of the stylize camera at these angles (degrees)."""
        towards = view_direction(*torch.deg2rad(torch.tensor([azimuth, elevation], dtype=torch.float64)))
        control = self._window.get_view_control()
        control.set_front(towards.tolist())
        control.set_up([0.0, 1.0, 0.0])

    @property
    def has_original(self) -> bool:
        return self._scene.original is not None

    def toggle_colors(self) -> bool:
        """Switch between the vertex colours and plain gray geometry (key C)."""
        self.gray = not self.gray
        _paint(self._scene, self.gray)
        self._window.update_geometry(self._scene.result)
        return True

    def toggle_texture(self) -> bool:
        """Switch between the vertex-coloured result and its textured copy (key T); False without one."""
        if self._textured_path is None:
            print("no textured copy to show: bake the run (cli.py bake RUN, or stylize --texture SIZE)")
            return False
        if self._textured_mesh is None:
            self._textured_mesh = _textured_o3d(_read_textured(self._textured_path, self._up))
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
        return True

    def step_frame(self, delta: int) -> bool:
        """Show the next (``delta`` 1, key N) or previous (-1, key B) morph frame, wrapping around;
        False when the view is not of a morph folder."""
        if not self._frames:
            print("no frames to step through: view a morph folder")
            return False
        self.frame = (self.frame + delta) % len(self._frames)
        shown = _read_o3d_mesh(self._frames[self.frame], self._up)
        result = self._scene.result
        result.vertices, result.vertex_normals = shown.vertices, shown.vertex_normals
        self._scene.colors = (np.asarray(shown.vertex_colors).copy() if shown.has_vertex_colors()
                              else np.full((len(shown.vertices), 3), GRAY))
        _paint(self._scene, self.gray)
        self._window.update_geometry(result)
        print(f"frame {self.frame} of {len(self._frames) - 1}", flush=True)
        return True

    def capture(self) -> np.ndarray:
        """Draw one frame and return it: [H, W, 3] float32 in [0, 1]."""
        self._window.poll_events()
        self._window.update_renderer()
        return np.asarray(self._window.capture_screen_float_buffer(do_render=True), dtype=np.float32)

    def run(self) -> None:
        """Hand control to the user until the window is closed."""
        print(_FRAME_KEY_HELP if self._frames else _KEY_HELP, flush=True)
        self._window.run()

    def close(self) -> None:
        self._window.destroy_window()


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


def offscreen_screenshot(target: ViewTarget, options: ViewOptions, path, *, azimuth: float | None = None,
                         elevation: float | None = None) -> Path:
    """Render the view without any window system (Open3D raycasting) and save it as PNG.

    The result (and the original beside it, when asked) is framed as the stylize previews are
    (:func:`~text2mesh.pipeline.render.cameras.fit_in_view`) and seen by the stylize loop's camera from
    the given angles (degrees); by default from the run's anchor, else azimuth 90, elevation 20.

    Args:
        target: the meshes to show.
        options: colour mode, original mesh on/off, image size.
        path: the .png file to write.
        azimuth: camera azimuth in degrees.
        elevation: camera elevation in degrees.
    """
    path = check_output_path(path, (".png",), "--screenshot")
    default = target.anchor or (90.0, 20.0)
    azimuth = default[0] if azimuth is None else azimuth
    elevation = default[1] if elevation is None else elevation
    width, height = options.size
    cameras = candidate_cameras(np.array([azimuth]), np.array([elevation]))
    if options.textured:
        image = _textured_screenshot(target, cameras, max(width, height))
        top, left = (image.shape[0] - height) // 2, (image.shape[1] - width) // 2
        return save_png(path, image[top : top + height, left : left + width])
    scene = _load_scene(target)
    _paint(scene, options.gray)
    parts = [scene.result]
    if options.show_original and scene.original is not None:
        parts.append(scene.original)
    vertices, faces, colors, offset = [], [], [], 0
    for part in parts:
        vertices.append(np.asarray(part.vertices))
        faces.append(np.asarray(part.triangles) + offset)
        colors.append(np.asarray(part.vertex_colors) if part.has_vertex_colors() else np.full_like(vertices[-1], GRAY))
        offset += len(vertices[-1])
    vertices = fit_in_view(torch.as_tensor(np.concatenate(vertices), dtype=torch.float64)).numpy()
    rendered = raycast_render(
        vertices.astype(np.float32),
        np.concatenate(faces).astype(np.int64),
        cameras,
        max(width, height),
        colors=np.concatenate(colors).astype(np.float32),
    )
    image = rendered.image[0].numpy()
    top, left = (image.shape[0] - height) // 2, (image.shape[1] - width) // 2
    return save_png(path, image[top : top + height, left : left + width])


def _textured_screenshot(target: ViewTarget, cameras, side: int) -> np.ndarray:
    """``[side, side, 3]`` raycast of the textured copy: the gray shading times the sampled texture."""
    if target.textured_path is None:
        raise ConfigError("--textured: this view has no mesh_textured.obj; bake the run first (cli.py bake RUN)")
    textured = _read_textured(target.textured_path, target.up)
    vertices = fit_in_view(torch.as_tensor(textured.vertices)).numpy().astype(np.float32)
    fragments = raycast_fragments(vertices, textured.faces, cameras, side)
    shaded = raycast_render(vertices, textured.faces, cameras, side).image[0].numpy()
    pixels = fragments.foreground_pixels.numpy()
    faces = fragments.face_ids.reshape(-1).numpy()[pixels]
    uvs = (fragments.foreground_bary.numpy()[:, :, None] * textured.corner_uvs[faces]).sum(1)
    image = shaded.reshape(-1, 3).copy()
    image[pixels] = np.clip(shaded.reshape(-1, 3)[pixels] / GRAY * _sample(textured.texture, uvs), 0, 1)
    return image.reshape(side, side, 3)
