"""Image files as stylization targets: PNG/JPEG of any size, alpha composited, clear errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from text2mesh.encoders import encode_image_file
from text2mesh.encoders.images import read_image_file
from text2mesh.errors import EncoderError


def _checker(height: int, width: int) -> np.ndarray:
    y, x = np.mgrid[0:height, 0:width]
    rgb = np.stack([(x * 255) // max(width - 1, 1), (y * 255) // max(height - 1, 1), ((x // 8 + y // 8) % 2) * 255], -1)
    return rgb.astype(np.uint8)


def test_png_at_the_input_size_is_read_exactly(tmp_path):
    rgb = _checker(64, 64)
    Image.fromarray(rgb).save(tmp_path / "a.png")
    pixels = read_image_file(tmp_path / "a.png", 64)
    assert pixels.shape == (1, 3, 64, 64) and pixels.dtype == torch.float32
    torch.testing.assert_close(pixels[0].permute(1, 2, 0), torch.from_numpy(rgb / 255.0).float(), rtol=0, atol=1e-7)


@pytest.mark.parametrize("background", [(1.0, 1.0, 1.0), (0.0, 0.5, 1.0)])
def test_alpha_is_composited_on_the_background(tmp_path, background):
    rgb = _checker(32, 32)
    alpha = np.zeros((32, 32), np.uint8)
    alpha[8:24, 8:24] = 255
    alpha[0:4, :] = 128
    Image.fromarray(np.dstack([rgb, alpha]), "RGBA").save(tmp_path / "cut.png")
    pixels = read_image_file(tmp_path / "cut.png", 32, background)[0].permute(1, 2, 0).numpy()
    a = alpha[..., None] / 255.0
    expected = (rgb / 255.0) * a + np.array(background) * (1 - a)
    np.testing.assert_allclose(pixels, expected, atol=1.5 / 255)
    np.testing.assert_allclose(pixels[30, 0], background, atol=1e-6)  # fully transparent corner


def test_palette_transparency_and_grayscale(tmp_path):
    palette = Image.new("P", (16, 16), 0)
    palette.putpalette([255, 0, 0, 0, 0, 255] + [0] * 762)
    palette.paste(1, (0, 0, 8, 16))
    palette.info["transparency"] = 0
    palette.save(tmp_path / "p.png", transparency=0)
    pixels = read_image_file(tmp_path / "p.png", 16, (0.0, 1.0, 0.0))[0]
    torch.testing.assert_close(pixels[:, 4, 2], torch.tensor([0.0, 0.0, 1.0]))   # opaque blue half
    torch.testing.assert_close(pixels[:, 4, 12], torch.tensor([0.0, 1.0, 0.0]))  # transparent: background
    Image.fromarray(np.full((20, 30), 77, np.uint8), "L").save(tmp_path / "g.jpg")
    gray = read_image_file(tmp_path / "g.jpg", 16)
    assert gray.shape == (1, 3, 16, 16)
    torch.testing.assert_close(gray, torch.full_like(gray, 77 / 255), atol=2 / 255, rtol=0)


def test_jpeg_of_any_size_is_resized_and_centre_cropped(tmp_path):
    rgb = np.zeros((300, 500, 3), np.uint8)
    rgb[:, 100:400] = (200, 30, 60)  # the centre square is one colour, the sides black
    Image.fromarray(rgb).save(tmp_path / "wide.jpg", quality=95)
    pixels = read_image_file(tmp_path / "wide.jpg", 64)
    assert pixels.shape == (1, 3, 64, 64)
    torch.testing.assert_close(pixels[0, :, 4:-4, 4:-4].mean(dim=(1, 2)), torch.tensor([200, 30, 60]) / 255.0,
                               atol=3 / 255, rtol=0)


def test_encode_image_file_equals_encoding_the_pixels(tmp_path, tiny_encoder):
    Image.fromarray(_checker(90, 70)).save(tmp_path / "t.png")
    out = encode_image_file(tiny_encoder, tmp_path / "t.png")
    assert out.shape == (1, tiny_encoder.embed_dim) and not out.requires_grad
    with torch.no_grad():
        expected = tiny_encoder.encode_image(read_image_file(tmp_path / "t.png", 64))
    torch.testing.assert_close(out, expected, rtol=0, atol=0)


def test_missing_file(tmp_path, tiny_encoder):
    with pytest.raises(EncoderError, match=r"target image .*nope\.png does not exist"):
        encode_image_file(tiny_encoder, tmp_path / "nope.png")


@pytest.mark.parametrize("content", [b"this is text, not a picture", b"\x89PNG\r\n\x1a\n" + b"\x00" * 20])
def test_unreadable_file(tmp_path, tiny_encoder, content):
    path = tmp_path / "bad.png"
    path.write_bytes(content)
    with pytest.raises(EncoderError, match=r"cannot read target image .*bad\.png .*give a PNG or JPEG file") as info:
        encode_image_file(tiny_encoder, path)
    assert "\n" not in str(info.value)


def test_directory_is_unreadable(tmp_path, tiny_encoder):
    with pytest.raises(EncoderError, match="cannot read target image"):
        encode_image_file(tiny_encoder, tmp_path)


@pytest.mark.parametrize("background", [(1.0, 1.0), (0.0, 2.0, 0.0), "white"])
def test_bad_background(tmp_path, tiny_encoder, background):
    Image.fromarray(_checker(8, 8)).save(tmp_path / "t.png")
    with pytest.raises(EncoderError, match="background must be three numbers"):
        encode_image_file(tiny_encoder, tmp_path / "t.png", background)
