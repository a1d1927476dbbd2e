import json
import math

import pytest
import torch

from tests.common import DEVICES, procedural
from text2mesh.errors import ConfigError
from text2mesh.pipeline.render import lights as lights_module
from text2mesh.pipeline.render.cameras import look_at_cameras
from text2mesh.pipeline.render.lights import KEY_MIN_FACING, LightRig, studio_rig, turned_rig
from text2mesh.pipeline.render.shading import Material, render


def test_studio_rig_layout():
    rig = studio_rig()
    assert rig.directions.shape == rig.colors.shape == (3, 3) and rig.ambient.shape == (3,)
    assert all(t.dtype == torch.float32 for t in (rig.directions, rig.colors, rig.ambient))
    torch.testing.assert_close(rig.directions.norm(dim=1), torch.ones(3))
    # The key is where the diffuse shading's light peaks; the fill comes from the left, the rim from behind.
    torch.testing.assert_close(rig.directions[0], torch.full((3,), 1 / math.sqrt(3)))
    assert rig.directions[1, 0] < 0 and rig.directions[2, 2] < 0
    assert (rig.colors[0] > rig.colors[1:]).all() and (rig.ambient < rig.colors[1]).all()


def test_json_round_trip_and_device():
    rig = turned_rig(studio_rig(), torch.Generator().manual_seed(5))
    data = json.loads(json.dumps(rig.to_json()))
    assert isinstance(data["directions"][0][0], float)
    again = LightRig.from_json(data)
    for a, b in zip((rig.directions, rig.colors, rig.ambient), (again.directions, again.colors, again.ambient)):
        assert torch.equal(a, b)
    assert rig.to("cpu").device == torch.device("cpu")
    for bad in ({"directions": [[0, 0, 1]], "colors": [[1, 1, 1]]}, {"directions": [[0, 0]], "colors": [[1, 1, 1]],
                "ambient": [0, 0, 0]}, {"directions": "up", "colors": [[1, 1, 1]], "ambient": [0, 0, 0]}):
        with pytest.raises(ConfigError):
            LightRig.from_json(bad)


@pytest.mark.parametrize("device", DEVICES)
def test_turned_rig_is_a_seeded_rotation_that_keeps_the_key_in_front(device):
    rig = studio_rig().to(device)
    turned = [turned_rig(rig, torch.Generator().manual_seed(seed)) for seed in range(200)]
    assert all(t.directions.device == rig.directions.device for t in turned)
    again = turned_rig(rig, torch.Generator().manual_seed(7))
    assert torch.equal(again.directions, turned[7].directions)  # the generator alone decides
    gram = rig.directions @ rig.directions.T
    keys = torch.stack([t.directions[0] for t in turned]).cpu()
    for t in turned:
        torch.testing.assert_close(t.directions @ t.directions.T, gram)  # rigid: angles between lights kept
        assert torch.equal(t.colors, rig.colors) and torch.equal(t.ambient, rig.ambient)
    assert keys[:, 2].min() >= KEY_MIN_FACING - 1e-6
    # The turns spread the key widely: azimuths over ~100 degrees, elevations over ~60.
    azimuth, elevation = torch.rad2deg(torch.atan2(keys[:, 0], keys[:, 2])), torch.rad2deg(torch.asin(keys[:, 1]))
    assert azimuth.max() - azimuth.min() > 80 and elevation.max() - elevation.min() > 45
    assert not torch.allclose(turned[0].directions, turned[1].directions)


def test_studio_rig_is_as_bright_as_the_diffuse_shading_on_a_white_ish_sphere():
    # The calibration the studio_rig docstring states: 0.529 both ways.
    vertices, faces = (torch.tensor(a) for a in procedural.uv_sphere(rings=24, segments=48))
    cameras = look_at_cameras(torch.arange(8) * (2 * math.pi / 8), torch.full((8,), 0.3))
    colors = torch.full((len(vertices), 3), 0.8)
    diffuse = render(vertices, faces, cameras, 128, colors=colors, smooth_normals=True)
    material = Material(torch.full((len(vertices),), 0.7), torch.zeros(len(vertices)))
    pbr = render(vertices, faces, cameras, 128, colors=colors, smooth_normals=True, material=material)
    assert abs(diffuse.image[diffuse.mask].mean().item() - 0.529) < 0.002
    assert abs(pbr.image[pbr.mask].mean().item() - diffuse.image[diffuse.mask].mean().item()) < 0.005
    assert lights_module.STUDIO_SCALE == 1.85
