"""The textured copy's files, read back as a user's tools read them: which image is which, and what it holds."""

import json
import math

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image

from tests.common import procedural
from text2mesh.io import mesh_from_arrays
from text2mesh.io.mesh import Normalization
from text2mesh.io.uv import unwrap
from text2mesh.pipeline.outputs.texture_bake import bake_maps
from text2mesh.pipeline.outputs.textured import write_textured
from text2mesh.pipeline.run.folders import RunFolder

SIZE = 64


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """A baked sphere with a colour ramp and a displacement ramp, written in a file frame (scale 3, moved)."""
    mesh = mesh_from_arrays(*procedural.icosphere(2), frame="sphere")
    layout = unwrap(mesh.vertices, mesh.faces, SIZE)
    colors = np.clip(0.5 + 0.4 * mesh.vertices * [1.0, -1.0, 0.5], 0, 1)
    height = 0.04 * mesh.vertices[:, 1]
    bake = bake_maps(mesh.vertices, mesh.normals, mesh.faces, layout, size=SIZE, colors=colors, displacement=height)
    frame = Normalization(center=np.array([1.0, -2.0, 0.5]), scale=3.0)
    folder = tmp_path_factory.mktemp("textured")
    result = write_textured(RunFolder(folder).textured, bake, mesh.vertices, frame)
    return folder, bake, mesh, frame, result


def _rgb(image) -> np.ndarray:
    return np.asarray(image.convert("RGB"), dtype=np.int16)


def test_the_glb_carries_the_colour_as_base_colour_and_the_relief_as_its_normal_map(written):
    folder, bake, mesh, frame, _ = written
    loaded = trimesh.load(RunFolder(folder).textured.glb, force="mesh", process=False)
    material = loaded.visual.material
    base, normal = _rgb(material.baseColorTexture), _rgb(material.normalTexture)
    np.testing.assert_array_equal(base, np.round(bake.color * 255))
    # a normal map: unit vectors in [-1, 1] around +z, and the bake's relief (the ramp tilts it)
    decoded = normal / 255.0 * 2 - 1
    assert np.abs(np.linalg.norm(decoded, axis=-1) - 1).max() < 0.02 and (decoded[..., 2] > 0.5).all()
    np.testing.assert_allclose(decoded, bake.normal, atol=1.5 / 255 * 2)
    assert np.abs(decoded[..., :2]).max() > 0.02
    # the same images as the files beside it, which the OBJ's material names
    np.testing.assert_array_equal(base, _rgb(Image.open(RunFolder(folder).textured.color)))
    np.testing.assert_array_equal(normal, _rgb(Image.open(RunFolder(folder).textured.normal)))
    mtl = (RunFolder(folder).textured.mtl).read_text().split()
    assert mtl[mtl.index("map_Kd") + 1] == RunFolder(folder).textured.color.name and mtl[mtl.index("norm") + 1] == RunFolder(folder).textured.normal.name
    assert mtl[mtl.index("disp") + 1] == RunFolder(folder).textured.displacement.name
    # the textured copy sits where the input file had the mesh
    np.testing.assert_allclose(loaded.vertices, frame.to_original(mesh.vertices[bake.layout.vertex_map]), atol=1e-5)


def test_the_displacement_map_decodes_to_file_units_with_its_recorded_midlevel_and_strength(written):
    folder, bake, mesh, frame, result = written
    image = Image.open(RunFolder(folder).textured.displacement)
    values = np.asarray(image, dtype=np.float64) / 65535
    assert image.mode.startswith("I")  # 16 bits, not 8
    strength, midlevel = float(image.text["text2mesh:displacement_strength"]), 0.5
    assert result.record["displacement"] == {"midlevel": 0.5, "strength": pytest.approx(strength, rel=1e-8)}
    decoded = (values - midlevel) * strength
    expected = bake.displacement * frame.scale  # file units: the frame's unit is 3 file units
    reach = np.abs(expected).max()
    # the 16 bits span the displacement's range: the largest one is at an end, the steps are 2 reach / 65535
    assert min(values.min(), 1 - values.max()) < 1e-4 and strength == pytest.approx(2 * reach, rel=1e-6)
    assert np.abs(decoded - expected).max() <= 1.01 * strength / 65535
    assert set(result.record["seconds"]) == {"unwrap", "rasterize", "evaluate", "dilate"}
    json.dumps(result.record)  # the record is what config.json keeps


def test_the_bake_is_silent_unless_asked_and_a_white_texture_renders_at_most_white(capsys):
    from text2mesh.pipeline.render.cameras import fit_in_view, look_at_cameras
    from text2mesh.pipeline.render.shading import render
    from text2mesh.pipeline.outputs.textured import bake_styled, render_textured

    mesh = mesh_from_arrays(*procedural.icosphere(2), frame="sphere")
    white = np.ones((len(mesh.vertices), 3), np.float32)
    bake = bake_styled(mesh.vertices, mesh.normals, mesh.faces,
                       colors=white, displacement=np.zeros(len(white), np.float32), size=128,
                       mode="interpolate")
    bake_styled(mesh.vertices, mesh.normals, mesh.faces,
                colors=white, displacement=np.zeros(len(white), np.float32), size=512, mode="field",
                field_style=lambda points: (torch.ones_like(points), points[:, 0] * 0))  # several chunks of texels
    assert capsys.readouterr().err == ""
    image = render_textured(bake, mesh.vertices, (30.0, 20.0), 96)
    assert float(image.max()) == 1.0  # the light is brighter than the albedo in places: clamped, as training renders
    with torch.no_grad():
        plain = render(fit_in_view(torch.as_tensor(mesh.vertices)), torch.as_tensor(mesh.faces),
                       look_at_cameras([math.radians(30.0)], [math.radians(20.0)]), 96, torch.as_tensor(white))
    foreground = plain.mask[0]
    assert float((image[foreground] - plain.image[0][foreground]).abs().mean()) < 0.01


def test_a_material_copy_renders_as_the_renderer_shades_its_material():
    """The check render of a pbr copy samples its base colour, roughness and metallic maps per pixel and
    shades them under the studio rig: it matches the renderer's own shading of the per-vertex material."""
    from text2mesh.pipeline.outputs.textured import bake_styled, render_textured
    from text2mesh.pipeline.render.cameras import fit_in_view, look_at_cameras
    from text2mesh.pipeline.render.shading import Material, render

    mesh = mesh_from_arrays(*procedural.icosphere(3), frame="sphere")
    count = len(mesh.vertices)
    height = (mesh.vertices[:, 1] - mesh.vertices[:, 1].min()) / np.ptp(mesh.vertices[:, 1])
    colors = np.stack([0.8 * np.ones(count), 0.3 + 0.4 * height, 0.2 * np.ones(count)], 1).astype(np.float32)
    roughness = (0.2 + 0.6 * height).astype(np.float32)
    metallic = (1 - height).astype(np.float32)
    bake = bake_styled(mesh.vertices, mesh.normals, mesh.faces, colors=colors,
                       displacement=np.zeros(count, np.float32), size=256, mode="interpolate",
                       roughness=roughness, metallic=metallic)
    image = render_textured(bake, mesh.vertices, (30.0, 20.0), 96)
    with torch.no_grad():
        material = Material(torch.from_numpy(roughness), torch.from_numpy(metallic))
        shaded = render(fit_in_view(torch.as_tensor(mesh.vertices)), torch.as_tensor(mesh.faces),
                        look_at_cameras([math.radians(30.0)], [math.radians(20.0)]), 96, torch.from_numpy(colors),
                        material=material)
        diffuse = render(fit_in_view(torch.as_tensor(mesh.vertices)), torch.as_tensor(mesh.faces),
                         look_at_cameras([math.radians(30.0)], [math.radians(20.0)]), 96, torch.from_numpy(colors))
    foreground = shaded.mask[0]
    error = float((image[foreground] - shaded.image[0][foreground]).abs().mean())
    assert error < 0.01, error  # the maps' 8-bit-free float bake, sampled bilinearly: only texel interpolation differs
    # and it is the material's shading, not the diffuse light: the two differ by far more
    assert float((image[foreground] - diffuse.image[0][foreground]).abs().mean()) > 5 * error + 0.02
