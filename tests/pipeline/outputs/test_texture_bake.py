"""Baked maps against independent oracles: the vertex values, the field itself, the renderer, geometry."""

import numpy as np
import pytest
import torch

from tests.common import procedural
from text2mesh.io import mesh_from_arrays
from text2mesh.io.uv import UVLayout, unwrap
from text2mesh.pipeline.outputs.texture_bake import bake_maps
from text2mesh.pipeline.outputs.textured import render_textured
from text2mesh.pipeline.render.cameras import fit_in_view, look_at_cameras
from text2mesh.pipeline.render.shading import render
from text2mesh.pipeline.render.uv_rasterizer import uv_rasterize

SIZE = 512


@pytest.fixture(scope="module")
def sphere():
    mesh = mesh_from_arrays(*procedural.icosphere(3), frame="sphere")
    layout = unwrap(mesh.vertices, mesh.faces, SIZE)
    # A gentle colour ramp over the surface: piecewise linear in UV up to the charts' distortion.
    colors = np.clip(0.5 + 0.3 * mesh.vertices[:, [0, 1, 2]] * [1.0, -1.0, 0.5], 0, 1).astype(np.float32)
    return mesh, layout, colors


def _bilinear(image: np.ndarray, uvs: np.ndarray) -> np.ndarray:
    """Sample ``[S, S, C]`` at glTF UVs with texel centres at (i + 0.5) / S (independent of the bake)."""
    size = image.shape[0]
    x, y = uvs[:, 0] * size - 0.5, uvs[:, 1] * size - 0.5
    c0, r0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - c0)[:, None], (y - r0)[:, None]
    at = lambda r, c: image[np.clip(r, 0, size - 1), np.clip(c, 0, size - 1)]  # noqa: E731
    return ((1 - fy) * ((1 - fx) * at(r0, c0) + fx * at(r0, c0 + 1)) + fy * ((1 - fx) * at(r0 + 1, c0)
                                                                              + fx * at(r0 + 1, c0 + 1)))


def _stencil_covered(coverage: np.ndarray, uvs: np.ndarray) -> np.ndarray:
    size = coverage.shape[0]
    c0, r0 = np.floor(uvs[:, 0] * size - 0.5).astype(int), np.floor(uvs[:, 1] * size - 0.5).astype(int)
    inside = np.ones(len(uvs), bool)
    for dr in (0, 1):
        for dc in (0, 1):
            inside &= coverage[np.clip(r0 + dr, 0, size - 1), np.clip(c0 + dc, 0, size - 1)]
    return inside


def test_interpolate_bake_samples_to_the_vertex_colours(sphere):
    mesh, layout, colors = sphere
    bake = bake_maps(mesh.vertices, mesh.normals, mesh.faces, layout,
                     size=SIZE, colors=colors, displacement=np.zeros(len(colors)))
    assert bake.mode == "interpolate" and bake.color.shape == (SIZE, SIZE, 3)
    seam = np.bincount(layout.vertex_map)[layout.vertex_map] > 1
    usable = ~seam & _stencil_covered(bake.coverage, layout.uvs)
    assert usable.mean() > 0.5
    sampled = _bilinear(bake.color, layout.uvs)
    error = np.abs(sampled - colors[layout.vertex_map]).max(1)[usable]
    assert error.max() < 1 / 255, f"{error.max() * 255:.2f} / 255"


def test_zero_displacement_gives_a_flat_normal_map_everywhere(sphere):
    mesh, layout, colors = sphere
    bake = bake_maps(mesh.vertices, mesh.normals, mesh.faces, layout,
                     size=128, colors=colors, displacement=np.zeros(len(colors)))
    np.testing.assert_allclose(bake.normal.reshape(-1, 3), np.tile([0.0, 0.0, 1.0], (128 * 128, 1)), atol=1e-6)
    assert (bake.displacement == 0).all()


def test_a_linear_height_tilts_the_normal_map_by_its_slope(sphere):
    # d = a (p . e): its surface gradient is a (e - (e . n) n), so the tangent-space normal is
    # (-a e.T, -a e.B, 1) normalized, with the tangent frame the bake exports per vertex.
    mesh, layout, colors = sphere
    direction, slope = np.array([0.6, 0.0, 0.8]), 0.05
    height = slope * mesh.vertices @ direction
    bake = bake_maps(mesh.vertices, mesh.normals, mesh.faces, layout, size=128, colors=colors, displacement=height)
    tangent = bake.tangents[:, :3].astype(np.float64)
    bitangent = bake.tangents[:, 3:] * np.cross(bake.normals, tangent)
    expected = np.stack([-slope * tangent @ direction, -slope * bitangent @ direction, np.ones(len(tangent))], 1)
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    seam = np.bincount(layout.vertex_map)[layout.vertex_map] > 1
    usable = ~seam & _stencil_covered(bake.coverage, layout.uvs)
    sampled = _bilinear(bake.normal, layout.uvs)
    # Per-face gradients against the smooth per-vertex frame: close, not equal.
    assert np.abs(sampled - expected)[usable].max() < 0.01
    assert np.abs(sampled[usable, :2]).max() > 0.03  # and the tilt is really there


def test_field_bake_is_the_field_at_each_texel(sphere):
    mesh, layout, colors = sphere
    weights = torch.tensor([[0.3, -0.2, 0.5], [0.1, 0.4, -0.3], [-0.5, 0.2, 0.1]])

    def field(points):  # a smooth function of position, as a style field is
        return torch.sigmoid(points @ weights), 0.02 * torch.sin(3 * points[:, 0]) * points[:, 1]

    bake = bake_maps(mesh.vertices, mesh.normals, mesh.faces, layout,
                     size=128, colors=colors, displacement=np.zeros(len(colors)), field_style=field)
    assert bake.mode == "field"
    face_ids, bary = uv_rasterize(torch.from_numpy(layout.uvs), torch.from_numpy(layout.faces), 128)
    hit = (face_ids >= 0).nonzero().squeeze(1)
    corners = torch.from_numpy(mesh.vertices[layout.vertex_map]).double()[torch.from_numpy(layout.faces)[face_ids[hit]]]
    points = (bary[hit][:, :, None] * corners).sum(1).float()
    with torch.no_grad():
        expected_colors, expected_height = field(points)
    rows, cols = (hit // 128).numpy(), (hit % 128).numpy()
    np.testing.assert_allclose(bake.color[rows, cols], expected_colors.numpy(), atol=1e-6)
    np.testing.assert_allclose(bake.displacement[rows, cols], expected_height.numpy(), atol=1e-7)


def test_dilation_fills_the_gutter_from_the_charts(sphere):
    mesh, layout, colors = sphere
    bake = bake_maps(mesh.vertices, mesh.normals, mesh.faces, layout,
                     size=128, colors=colors, displacement=np.zeros(len(colors)), padding=3)
    grown = np.zeros_like(bake.coverage)
    # Texels within 3 steps (8-neighbourhood) of a chart texel: the dilation's reach.
    frontier = bake.coverage.copy()
    for _ in range(3):
        padded = np.pad(frontier, 1)
        frontier = np.any([padded[i:i + 128, j:j + 128] for i in range(3) for j in range(3)], axis=0)
    grown = frontier & ~bake.coverage
    assert grown.any()
    assert (bake.color[grown].max(1) > 0.1).all()  # no black gutter texel next to a chart
    assert (bake.color[~frontier] == 0).all()  # beyond the reach: untouched


def test_textured_render_matches_the_vertex_colour_render(sphere):
    mesh, layout, colors = sphere
    bake = bake_maps(mesh.vertices, mesh.normals, mesh.faces, layout,
                     size=1024, colors=colors, displacement=np.zeros(len(colors)))
    anchor, size = (30.0, 20.0), 256
    textured = render_textured(bake, mesh.vertices, anchor, size).numpy()
    cameras = look_at_cameras(torch.tensor([np.radians(anchor[0])]), torch.tensor([np.radians(anchor[1])]))
    with torch.no_grad():
        plain = render(fit_in_view(torch.from_numpy(mesh.vertices)), torch.from_numpy(mesh.faces), cameras, size,
                       torch.from_numpy(colors))
    foreground = plain.mask[0].numpy()
    assert foreground.mean() > 0.3
    mse = float(((textured[foreground] - plain.image[0].numpy()[foreground]) ** 2).mean())
    assert 10 * np.log10(1 / mse) >= 35


def _plane(count: int = 9):
    """A flat square patch in z = 0 of ``count x count`` vertices over [-1, 1]^2, normals +z."""
    x, y = np.meshgrid(np.linspace(-1, 1, count), np.linspace(-1, 1, count), indexing="xy")
    vertices = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    index = np.arange(count * count).reshape(count, count)
    a, b, c, d = index[:-1, :-1].ravel(), index[:-1, 1:].ravel(), index[1:, :-1].ravel(), index[1:, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])]).astype(np.int64)
    return vertices, faces


@pytest.mark.parametrize("mirror, handedness", [((1, 1), 1.0), ((-1, 1), -1.0), ((1, -1), -1.0), ((-1, -1), 1.0)])
def test_the_normal_map_shades_the_displaced_slope_in_an_engine_for_either_handedness(mirror, handedness):
    """An engine's glTF shading, n = normalize(x T + y B + z N) with B = w (N x T), must give the normal of
    the displaced surface, whichever way the charts are mirrored (w = -1 on a mirrored chart)."""
    vertices, faces = _plane()
    normals = np.tile([0.0, 0.0, 1.0], (len(vertices), 1))
    uvs = 0.5 + 0.45 * vertices[:, :2] * np.array(mirror, float)  # the UVs' own frame: u along +-x, v along +-y
    layout = UVLayout(np.arange(len(vertices)), faces, uvs.astype(np.float32), "test")
    direction, slope = np.array([0.6, 0.8, 0.0]), 0.1
    bake = bake_maps(vertices, normals, faces, layout,
                     size=64, colors=np.full((len(vertices), 3), 0.5), displacement=slope * vertices @ direction)
    assert (bake.tangents[:, 3] == handedness).all()
    tangent, sign = bake.tangents[:, :3].astype(np.float64), bake.tangents[:, 3:].astype(np.float64)
    np.testing.assert_allclose(tangent, np.tile([mirror[0], 0.0, 0.0], (len(vertices), 1)), atol=1e-6)  # along +u
    bitangent = sign * np.cross(normals, tangent)
    texels = bake.normal[bake.coverage].astype(np.float64)  # [N, 3], one frame everywhere on the flat patch
    shaded = texels[:, :1] * tangent[0] + texels[:, 1:2] * bitangent[0] + texels[:, 2:] * normals[0]
    shaded /= np.linalg.norm(shaded, axis=1, keepdims=True)
    displaced_normal = np.array([-slope * direction[0], -slope * direction[1], 1.0])
    displaced_normal /= np.linalg.norm(displaced_normal)
    assert np.abs(shaded - displaced_normal).max() < 1e-4


@pytest.mark.parametrize("progress", [False, True])
def test_the_field_bake_shows_its_progress_only_when_asked(sphere, capsys, progress):
    """A batch job or `--no-progress` must not print a bar into its log; `bake` asks for one."""
    mesh, layout, colors = sphere
    bake_maps(mesh.vertices, mesh.normals, mesh.faces, layout,
              size=512, colors=colors, displacement=np.zeros(len(colors)),
              field_style=lambda points: (torch.sigmoid(points), points[:, 0] * 0), progress=progress)  # several chunks
    err = capsys.readouterr().err
    assert ("bake: the field at every texel" in err) == progress
