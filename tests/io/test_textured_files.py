"""The textured GLB and OBJ + MTL writers, read back by trimesh and Open3D, and the glTF validator."""

import io

import numpy as np
import open3d as o3d
import pytest
import trimesh
from PIL import Image

from tests.common import procedural
from tests.gltf import validate_gltf
from text2mesh.io import mesh_from_arrays, save_mesh
from text2mesh.io.uv import unwrap
from text2mesh.io.writers import write_textured_glb, write_textured_obj


def _png(image: np.ndarray) -> bytes:
    stream = io.BytesIO()
    Image.fromarray(image).save(stream, format="PNG")
    return stream.getvalue()


@pytest.fixture(scope="module")
def textured():
    vertices, faces = procedural.torus()
    layout = unwrap(vertices, faces, 64)
    mesh = mesh_from_arrays(vertices, faces, frame=None)
    normals = mesh.normals[layout.vertex_map]
    helper = np.cross(normals, [0.0, 0.0, 1.0])
    helper[np.linalg.norm(helper, axis=1) < 1e-6] = [1.0, 0.0, 0.0]
    tangents = np.concatenate([helper / np.linalg.norm(helper, axis=1, keepdims=True), np.ones((len(helper), 1))], 1)
    grid = np.indices((64, 64)).transpose(1, 2, 0)
    color = np.concatenate([grid * 4, np.full((64, 64, 1), 200)], 2).astype(np.uint8)  # distinct texels
    flat = np.full((64, 64, 3), (128, 128, 255), np.uint8)
    return vertices[layout.vertex_map], layout, normals, tangents, color, flat


def _check_open3d_reads(path, color, normal, faces):
    """Open3D's model reader finds the mesh, its UVs and both textures (base colour and normal)."""
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        model = o3d.io.read_triangle_model(str(path))
    (mesh,) = model.meshes
    assert len(mesh.mesh.triangles) == faces and len(mesh.mesh.triangle_uvs) == 3 * faces
    material = model.materials[mesh.material_idx]
    np.testing.assert_array_equal(np.asarray(material.albedo_img)[..., :3], color)
    np.testing.assert_array_equal(np.asarray(material.normal_img)[..., :3], normal)


def test_textured_glb_reads_back_and_passes_the_validator(tmp_path, textured):
    vertices, layout, normals, tangents, color, flat = textured
    path = tmp_path / "mesh.glb"
    path.write_bytes(write_textured_glb(vertices, layout.faces, layout.uvs, normals=normals, tangents=tangents,
                                        color_png=_png(color), normal_png=_png(flat)))
    (report,) = validate_gltf(path)
    assert report["errors"] == 0 and report["warnings"] == 0, report["messages"]
    loaded = trimesh.load(path, force="mesh", process=False)
    np.testing.assert_allclose(loaded.vertices, vertices, atol=1e-6)
    np.testing.assert_array_equal(loaded.faces, layout.faces)
    np.testing.assert_allclose(loaded.visual.uv, np.column_stack([layout.uvs[:, 0], 1 - layout.uvs[:, 1]]), atol=1e-6)
    material = loaded.visual.material
    np.testing.assert_array_equal(np.asarray(material.baseColorTexture.convert("RGB")), color)
    np.testing.assert_array_equal(np.asarray(material.normalTexture.convert("RGB")), flat)
    assert material.metallicFactor == 0 and material.roughnessFactor == 1
    _check_open3d_reads(path, color, flat, len(layout.faces))


def test_textured_obj_reads_back_with_its_texture(tmp_path, textured):
    vertices, layout, normals, _, color, flat = textured
    (tmp_path / "texture.png").write_bytes(_png(color))
    (tmp_path / "normal.png").write_bytes(_png(flat))
    obj, mtl = write_textured_obj(vertices, layout.faces, layout.uvs, normals, "mesh.mtl",
                                  {"map_Kd": "texture.png", "norm": "normal.png"})
    (tmp_path / "mesh.obj").write_bytes(obj)
    (tmp_path / "mesh.mtl").write_bytes(mtl)
    loaded = trimesh.load(tmp_path / "mesh.obj", force="mesh", process=False, maintain_order=True)
    np.testing.assert_allclose(loaded.vertices, vertices, atol=1e-6)
    # trimesh's uv is bottom-up, as OBJ's vt: our top-down v flipped once on the way out and once back in.
    np.testing.assert_allclose(loaded.visual.uv, np.column_stack([layout.uvs[:, 0], 1 - layout.uvs[:, 1]]), atol=1e-6)
    np.testing.assert_array_equal(np.asarray(loaded.visual.material.image.convert("RGB")), color)
    _check_open3d_reads(tmp_path / "mesh.obj", color, flat, len(layout.faces))


def test_every_glb_we_write_passes_the_validator(tmp_path):
    vertices, faces = procedural.icosphere(2)
    plain = tmp_path / "plain.glb"
    coloured = tmp_path / "coloured.glb"
    save_mesh(mesh_from_arrays(vertices, faces), plain)
    save_mesh(mesh_from_arrays(vertices, faces, colors=np.clip(vertices + 0.5, 0, 1)), coloured)
    for report in validate_gltf(plain, coloured):
        assert report["errors"] == 0 and report["warnings"] == 0, report["messages"]
