"""The meshes the viewer shows, read into Open3D (the result, the original beside it, the textured
copy), the camera that frames them and the renderer's light baked into their colours.

A ``--material pbr`` result keeps its per-vertex roughness and metallic (from its mesh.ply) and is lit
as the renderer lights a material: the glTF BRDF under the studio rig, per vertex, which the window
can turn about the view's vertical (key L). Open3D's own lit shader is not used: its lights and tone
mapping are not the renderer's, so the window would not look like render.png or ``--screenshot``."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from text2mesh.errors import MeshError
from text2mesh.io import load_mesh
from text2mesh.io.files import load_vertex_material
from text2mesh.io.colors import GRAY
from text2mesh.io.images import to_uint8
from text2mesh.io.mesh import up_rotation
from text2mesh.pipeline.render.cameras import PREVIEW_MARGIN, cameras_from_degrees
from text2mesh.pipeline.render.lights import LightRig, studio_rig
from text2mesh.pipeline.render.pbr import linear_to_srgb, radiance, srgb_to_linear
from text2mesh.pipeline.field.network import uniform_material
from text2mesh.pipeline.render.shading import Material, light

if TYPE_CHECKING:
    from text2mesh.pipeline.viewer.target import ViewTarget

__all__ = ["ShownScene", "TexturedMesh", "ViewPose", "load_scene", "paint", "read_o3d_mesh", "read_textured",
           "textured_o3d", "sample_texture", "view_pose", "lit_colors", "turned_light", "o3d_mesh",
           "shown_material"]


@dataclasses.dataclass
class ShownScene:
    """The Open3D geometry of a view: the result, its colours, and the original beside it."""

    result: object  # open3d.geometry.TriangleMesh
    colors: np.ndarray  # [V, 3] float64, the result's own vertex colours (gray when it has none)
    original: object | None  # open3d.geometry.TriangleMesh placed to the right of the result
    material: tuple[np.ndarray, np.ndarray] | None = None  # a pbr result's (roughness [V], metallic [V])


def read_o3d_mesh(path: Path, up: str):
    """The file through the project's reader (same formats, repairs and errors), in its own frame
    turned so that ``up`` points along +y."""
    return o3d_mesh(load_mesh(path, frame=None, up=up))


def o3d_mesh(mesh):
    """The Open3D triangle mesh of a loaded :class:`~text2mesh.io.Mesh` (normals and colours kept)."""
    # deferred: Open3D takes about 2 s to import; only FBX files and the viewer need it
    import open3d as o3d

    shown = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.asarray(mesh.vertices, np.float64)),
        o3d.utility.Vector3iVector(np.asarray(mesh.faces, np.int32)),
    )
    shown.vertex_normals = o3d.utility.Vector3dVector(np.asarray(mesh.normals, np.float64))
    if mesh.colors is not None:
        shown.vertex_colors = o3d.utility.Vector3dVector(np.asarray(mesh.colors, np.float64))
    shown.compute_triangle_normals()  # without them the window's renderer draws the mesh unlit
    return shown


@dataclasses.dataclass
class TexturedMesh:
    """A textured copy: arrays in its file's frame, glTF UVs (v down) per corner, the base colour image."""

    vertices: np.ndarray  # [V, 3]
    faces: np.ndarray  # [F, 3]
    corner_uvs: np.ndarray  # [F, 3, 2]
    texture: np.ndarray  # [H, W, 3] float32 in [0, 1]


def read_textured(path: Path, up: str) -> TexturedMesh:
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
    return TexturedMesh(vertices, faces, flipped[faces], texture)


def textured_o3d(textured: TexturedMesh):
    # deferred: Open3D takes about 2 s to import; only FBX files and the viewer need it
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(textured.vertices),
                                     o3d.utility.Vector3iVector(textured.faces.astype(np.int32)))
    mesh.compute_vertex_normals()
    mesh.triangle_uvs = o3d.utility.Vector2dVector(textured.corner_uvs.reshape(-1, 2))
    mesh.triangle_material_ids = o3d.utility.IntVector(np.zeros(len(textured.faces), dtype=np.int32))
    mesh.textures = [o3d.geometry.Image(np.ascontiguousarray(to_uint8(textured.texture)))]
    return mesh


def sample_texture(texture: np.ndarray, uvs: np.ndarray) -> np.ndarray:
    """Bilinear samples ``[N, 3]`` of ``[H, W, 3]`` at glTF UVs ``[N, 2]`` (texel centres at (i + 0.5) / size)."""
    image = torch.from_numpy(texture).permute(2, 0, 1)[None]
    grid = torch.from_numpy(uvs * 2 - 1).float()[None, None]
    return torch.nn.functional.grid_sample(image, grid, mode="bilinear", align_corners=False)[0, :, 0].T.numpy()


def load_scene(target: ViewTarget) -> ShownScene:
    loaded = load_mesh(target.mesh_path, frame=None, up=target.up)
    result, material = o3d_mesh(loaded), load_vertex_material(target.mesh_path, loaded)
    if result.has_vertex_colors():
        colors = np.asarray(result.vertex_colors).copy()
    else:
        colors = np.full((len(result.vertices), 3), GRAY)
    original = None
    if target.original_path is not None:
        original = read_o3d_mesh(target.original_path, target.up)
        original.paint_uniform_color([GRAY] * 3)
        low, high = result.get_min_bound(), result.get_max_bound()
        gap = 0.15 * float(np.max(high - low))
        shift = high[0] + gap - original.get_min_bound()[0]
        original.translate([shift, low[1] - original.get_min_bound()[1], 0.0])
    return ShownScene(result, colors, original, material)


def paint(scene: ShownScene, gray: bool) -> None:
    # deferred: Open3D takes about 2 s to import; only FBX files and the viewer need it
    import open3d as o3d

    shown = np.full_like(scene.colors, GRAY) if gray else scene.colors
    scene.result.vertex_colors = o3d.utility.Vector3dVector(shown)


@dataclasses.dataclass(frozen=True)
class ViewPose:
    """The stylize loop's camera on meshes framed as the offscreen screenshot frames them, in their own space.

    Attributes:
        center: [3] the point looked at (the middle of the meshes' bounding box).
        eye: [3] the camera's position.
        rotation: [3, 3] world to view rotation, OpenGL's view axes (x right, y up, looking down -z).
        fov: the vertical field of view, radians, of the square view that the screenshot crops.
    """

    center: np.ndarray
    eye: np.ndarray
    rotation: np.ndarray
    fov: float

    @property
    def up(self) -> np.ndarray:
        return self.rotation[1]


def view_pose(points: np.ndarray, angles: tuple[float, float]) -> ViewPose:
    """Where the camera is to see ``points`` [N, 3] from (azimuth, elevation) ``angles`` in degrees, so
    that the view shows what ``--screenshot`` renders: :func:`fit_in_view`'s framing, moved back into
    the points' own space (the camera is placed rather than the meshes moved)."""
    low, high = points.min(axis=0), points.max(axis=0)
    center = (low + high) / 2
    scale = (1 - PREVIEW_MARGIN) / max(float(np.linalg.norm(points - center, axis=1).max()), 1e-12)
    camera = cameras_from_degrees([angles[0]], [angles[1]])  # in the framed space
    rotation = camera.world_to_view[0, :3, :3].double().numpy()
    return ViewPose(center, center + camera.eye[0].double().numpy() / scale, rotation, float(camera.fov[0]))


def shown_material(scene: ShownScene, with_original: bool) -> Material | None:
    """The renderer's material of a pbr result (None for a diffuse one), followed, ``with_original``, by the
    original's: the field's starting dielectric, so both are shaded alike."""
    if scene.material is None:
        return None
    roughness, metallic = (torch.from_numpy(np.asarray(values, np.float32)) for values in scene.material)
    if with_original:
        start = uniform_material(len(scene.original.vertices))
        roughness, metallic = torch.cat([roughness, start.roughness]), torch.cat([metallic, start.metallic])
    return Material(roughness, metallic)


def turned_light(degrees: float):
    """The studio rig turned by ``degrees`` about the view's vertical axis (the window's key L)."""
    rig = studio_rig()
    angle = np.radians(degrees)
    turn = torch.tensor([[np.cos(angle), 0.0, np.sin(angle)], [0.0, 1.0, 0.0], [-np.sin(angle), 0.0, np.cos(angle)]],
                        dtype=torch.float32)
    return LightRig(rig.directions @ turn.T, rig.colors, rig.ambient)


def lit_colors(mesh, albedo, rotation: np.ndarray, translation: np.ndarray, material=None,
               light_turn: float = 0.0) -> np.ndarray:
    """``[V, 3]`` vertex colours of ``mesh`` lit as the stylize renderer lights it, for a camera of
    OpenGL world-to-view ``rotation`` [3, 3] and ``translation`` [3] (its light moves with the view).

    Args:
        mesh: an Open3D triangle mesh with vertex normals.
        albedo: [V, 3] or [3] colours in [0, 1] (the base colour with a material).
        material: ``(roughness [V], metallic [V])`` of a pbr result, shaded by the BRDF under the studio
            rig turned by ``light_turn`` degrees; None: the reference's diffuse light.
    """
    normals = np.asarray(mesh.vertex_normals) @ rotation.T
    points = np.asarray(mesh.vertices) @ rotation.T + translation
    towards = np.where(np.einsum("ij,ij->i", points, normals) > 0, -1.0, 1.0)  # turned to the camera
    base = np.broadcast_to(np.asarray(albedo, np.float64), normals.shape)
    if material is not None:
        with torch.no_grad():
            linear = radiance(srgb_to_linear(torch.from_numpy(np.ascontiguousarray(base))),
                              *(torch.from_numpy(np.asarray(values, np.float64)) for values in material),
                              torch.from_numpy(normals * towards[:, None]), torch.from_numpy(-points),
                              turned_light(light_turn))
            colours = linear_to_srgb(linear.clamp(0, 1)).numpy()
    else:
        colours = base * light(towards * normals.sum(axis=1))[:, None]
    return np.ascontiguousarray(np.clip(colours, 0, 1))
