import numpy as np
import pytest
import torch

from tests.common import DEVICES, procedural
from text2mesh.errors import ConfigError, MeshError
from text2mesh.pipeline.render.cameras import look_at_cameras
from text2mesh.pipeline.render.rasterizer import Fragments, rasterize
from text2mesh.pipeline.render.raycast import raycast_fragments, raycast_render
from text2mesh.pipeline.render.shading import Render, render

SHAPES = {
    "sphere": lambda: procedural.uv_sphere(rings=32, segments=64),
    "torus": lambda: procedural.torus(),
    "cube": lambda: procedural.cube(),
    "nonmanifold": lambda: procedural.nonmanifold_fan(blades=4),
    "vase": lambda: procedural.vase(),
}
AZIMUTHS = [0.0, 0.9, 2.2, 3.5, 5.0, 0.4]
ELEVATIONS = [0.0, 0.5, -0.7, 1.2, 0.2, 1.5707963]


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("name", sorted(SHAPES))
def test_rasterizer_agrees_with_open3d(name, device):
    vertices, faces = SHAPES[name]()
    cameras = look_at_cameras(AZIMUTHS, ELEVATIONS)
    oracle = raycast_render(vertices, faces, cameras, 96)
    ours = render(torch.tensor(vertices, device=device), torch.tensor(faces, device=device), cameras.to(device), 96)
    ids, oracle_ids = ours.face_ids.cpu(), oracle.face_ids
    foreground = (ids >= 0) | (oracle_ids >= 0)
    assert foreground.float().mean() > 0.05
    agree = (ids == oracle_ids)[foreground].float().mean().item()
    assert agree >= 0.995, f"{name}: face ids agree on {agree:.4f} of the foreground"
    both = (ids == oracle_ids) & (ids >= 0)
    depth_error = (ours.depth.cpu() - oracle.depth)[both].abs().max().item()
    assert depth_error <= 1e-4 * 2.0, f"{name}: depth differs by {depth_error:.2e}"
    image_error = (ours.image.cpu() - oracle.image)[both].abs().max().item()
    assert image_error < 1e-4  # the same shading of the same faces
    assert torch.equal(ours.mask.cpu(), ids >= 0) and torch.equal(oracle.mask, oracle_ids >= 0)


def test_layout_matches_the_torch_renderer():
    vertices, faces = procedural.torus()
    cameras = look_at_cameras([0.0, 1.0], [0.3, 0.3])
    colors = np.random.default_rng(0).uniform(0, 1, (len(vertices), 3)).astype(np.float32)
    oracle = raycast_render(vertices, faces, cameras, 40, colors=colors, background=(0.0, 0.5, 1.0))
    ours = render(torch.tensor(vertices), torch.tensor(faces), cameras, 40, colors=torch.tensor(colors),
                  background=(0.0, 0.5, 1.0))
    assert isinstance(oracle, Render)
    for name in ("image", "mask", "face_ids", "depth"):
        a, b = getattr(oracle, name), getattr(ours, name)
        assert a.shape == b.shape and a.dtype == b.dtype and a.device.type == "cpu", name
    assert not oracle.image.requires_grad
    torch.testing.assert_close(oracle.image[~oracle.mask], torch.tensor([0.0, 0.5, 1.0]).expand(int((~oracle.mask).sum()), 3))
    same = oracle.face_ids == ours.face_ids
    # Colours are interpolated with Open3D's own barycentrics: close to ours, not identical.
    assert (oracle.image - ours.image)[same].abs().max() < 2e-3


def test_fragments_and_smooth_normals():
    vertices, faces = procedural.uv_sphere(rings=12, segments=24)
    cameras = look_at_cameras(0.7, 0.1)
    fragments = raycast_fragments(vertices, faces, cameras, 48)
    assert isinstance(fragments, Fragments) and fragments.bary.shape == (1, 48, 48, 3)
    torch.testing.assert_close(fragments.bary[fragments.mask].sum(-1), torch.ones(int(fragments.mask.sum())))
    ours = rasterize(torch.tensor(vertices), torch.tensor(faces), cameras, 48)
    same = ours.face_ids == fragments.face_ids
    assert (ours.bary - fragments.bary)[same].abs().max() < 1e-3
    smooth = raycast_render(vertices, faces, cameras, 48, smooth_normals=True)
    reference = render(torch.tensor(vertices), torch.tensor(faces), cameras, 48, smooth_normals=True)
    assert (smooth.image - reference.image)[same].abs().max() < 2e-3


def test_tensor_inputs_and_misses():
    vertices, faces = procedural.cube()
    cameras = look_at_cameras([0.0, 0.0], [0.0, 0.0])
    out = raycast_render(torch.tensor(vertices) + torch.tensor([0.0, 5.0, 0.0]), torch.tensor(faces), cameras, 16)
    assert (out.face_ids == -1).all() and (out.depth == 0).all() and (out.image == 1).all()
    empty = raycast_render(vertices, faces[:0], cameras, 8)
    assert not empty.mask.any()


def test_invalid_inputs_raise():
    vertices, faces = procedural.cube()
    cameras = look_at_cameras(0.0, 0.0)
    with pytest.raises(MeshError):
        raycast_render(vertices[:, :2], faces, cameras, 8)
    with pytest.raises(MeshError):
        raycast_render(vertices, faces + 100, cameras, 8)
    with pytest.raises(MeshError):
        raycast_render(vertices, faces.astype(np.float32), cameras, 8)
    with pytest.raises(MeshError):
        raycast_render(np.full_like(vertices, np.nan), faces, cameras, 8)
    with pytest.raises(ConfigError):
        raycast_render(vertices, faces, cameras, 0)
    with pytest.raises(ConfigError):
        raycast_render(vertices, faces, None, 8)
    with pytest.raises(MeshError):
        raycast_render(vertices, faces, cameras, 8, colors=np.ones((3, 3)))
