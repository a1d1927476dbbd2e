"""End to end: a small style field on a sphere, optimised against the demo encoder, turns the colour
the prompt names, judged by pixel statistics of the renders (independent of the encoder)."""

from __future__ import annotations

import math

import pytest
import torch

from text2mesh.encoders import load_encoder
from text2mesh.io import procedural
from text2mesh.pipeline.augment import global_augment, local_augment
from text2mesh.pipeline.cameras import look_at_cameras
from text2mesh.pipeline.shading import render

ANCHOR_AZIMUTH, ANCHOR_ELEVATION = 0.5, 0.3


class ColourField(torch.nn.Module):
    """Fourier features of the position -> MLP -> colour 0.5 + tanh / 2 (gray at the start)."""

    def __init__(self, frequencies: int = 128, sigma: float = 5.0, width: int = 128):
        super().__init__()
        self.register_buffer("basis", torch.randn(3, frequencies) * sigma)
        self.mlp = torch.nn.Sequential(
            torch.nn.Linear(2 * frequencies, width), torch.nn.ReLU(),
            torch.nn.Linear(width, width), torch.nn.ReLU(),
            torch.nn.Linear(width, 3))
        torch.nn.init.zeros_(self.mlp[-1].weight)
        torch.nn.init.zeros_(self.mlp[-1].bias)

    def forward(self, points):
        projected = 2 * math.pi * points @ self.basis
        return 0.5 + torch.tanh(self.mlp(torch.cat([projected.sin(), projected.cos()], -1))) / 2


def _views(generator, count):
    azimuth = ANCHOR_AZIMUTH + torch.randn(count, generator=generator) * math.pi / 4
    elevation = (ANCHOR_ELEVATION + torch.randn(count, generator=generator) * math.pi / 4).clamp(-1.3, 1.3)
    return look_at_cameras(azimuth, elevation)


def _stylize(prompt: str, steps: int, seed: int = 0):
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    encoder = load_encoder("demo")
    # the stylize frame: the sphere filling the unit sphere (see text2mesh.io.fit_unit_sphere)
    vertices, faces = (torch.from_numpy(a) for a in procedural.icosphere(subdivisions=4))
    vertices = vertices / vertices.norm(dim=-1).max()
    field = ColourField()
    optimizer = torch.optim.Adam(field.parameters(), lr=2e-3)
    target = torch.nn.functional.normalize(encoder.encode_text([prompt]), dim=-1)
    for _ in range(steps):
        colours = field(vertices)
        images = render(vertices, faces, _views(generator, 5), encoder.image_size, colours).image.permute(0, 3, 1, 2)
        loss = 0
        for augment in (global_augment, local_augment):
            embedding = encoder.encode_image(augment(images, generator)).mean(0, keepdim=True)
            loss = loss - torch.cosine_similarity(embedding, target).sum()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        cameras = look_at_cameras(torch.linspace(0, 2 * math.pi, 9)[:-1] + ANCHOR_AZIMUTH, ANCHOR_ELEVATION)
        result = render(vertices, faces, cameras, encoder.image_size, field(vertices))
    return result.image[result.mask]  # [N, 3] foreground pixels


def _hue_saturation(pixels):
    """Hue in degrees [0, 360) and saturation (max - min) / max of RGB pixels [N, 3]."""
    top, _ = pixels.max(-1)
    bottom, _ = pixels.min(-1)
    spread = (top - bottom).clamp(min=1e-6)
    r, g, b = pixels.unbind(-1)
    hue = torch.where(top == r, ((g - b) / spread) % 6, torch.where(top == g, (b - r) / spread + 2, (r - g) / spread + 4))
    return hue * 60, (top - bottom) / top.clamp(min=1e-6)


def test_hue_of_prototypes():
    hue, saturation = _hue_saturation(torch.tensor([[0.9, 0.1, 0.1], [0.9, 0.85, 0.1], [0.1, 0.2, 0.9], [0.5, 0.5, 0.5]]))
    assert hue[0] < 10 and 50 < hue[1] < 65 and 220 < hue[2] < 240
    assert saturation[3] == 0


@pytest.mark.slow
def test_red_sphere_turns_red():
    pixels = _stylize("a red sphere", steps=100)
    mean = pixels.mean(0)
    print("mean foreground colour", mean.tolist())
    assert mean[0] - max(mean[1], mean[2]) > 0.25


@pytest.mark.slow
def test_blue_and_yellow_stripes_give_two_colour_clusters():
    pixels = _stylize("a blue and yellow striped sphere", steps=200)
    hue, saturation = _hue_saturation(pixels)
    coloured = saturation > 0.3
    blue = (coloured & (hue > 190) & (hue < 260)).float().mean()
    yellow = (coloured & (hue > 35) & (hue < 75)).float().mean()
    print(f"blue {blue:.2f}, yellow {yellow:.2f}")
    assert blue >= 0.2 and yellow >= 0.2
