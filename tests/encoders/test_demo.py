"""The demo encoder's loader: open_clip architecture, shipped files, checksum-verified weights."""

from __future__ import annotations

import json
import shutil

import numpy as np
import open_clip
import pytest
import torch
from safetensors.torch import load_file

from tests.common import DEVICES
from text2mesh.encoders.demo import CONFIG_FILE, DEMO_DIRECTORY, WEIGHTS_FILE, load_demo_model
from text2mesh.errors import EncoderError


@pytest.fixture(scope="module")
def demo():
    return load_demo_model()


@pytest.fixture
def copied(tmp_path):
    """A private copy of the shipped files, safe to damage."""
    for name in (CONFIG_FILE, WEIGHTS_FILE):
        shutil.copy(DEMO_DIRECTORY / name, tmp_path / name)
    return tmp_path


def test_shipped_files_and_size():
    weights = DEMO_DIRECTORY / WEIGHTS_FILE
    assert weights.stat().st_size <= 16 * 2**20
    assert (DEMO_DIRECTORY / "MODEL_CARD.md").read_text().startswith("# text2mesh demo encoder")
    config = json.loads((DEMO_DIRECTORY / CONFIG_FILE).read_text())
    assert config["weights"]["bytes"] == weights.stat().st_size
    assert all(v.dtype == torch.float16 for v in load_file(weights).values())


def test_load_returns_open_clip_clip_in_eval_mode(demo):
    model, info = demo
    assert isinstance(model, open_clip.model.CLIP)
    assert not model.training
    assert not any(p.requires_grad for p in model.parameters())
    assert all(p.dtype == torch.float32 for p in model.parameters())
    assert info["image_size"] == model.visual.image_size[0] == 64
    assert info["context_length"] == model.context_length == 32
    assert len(info["mean"]) == len(info["std"]) == 3 and min(info["std"]) > 0


def test_image_embedding_does_not_depend_on_the_rest_of_the_batch(demo):
    """Inference normalises with stored statistics: a BatchNorm left in training mode would make
    every view's embedding depend on the other views of the stylize loop's batch."""
    model, info = demo
    images = torch.rand(4, 3, info["image_size"], info["image_size"], generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        together = model.encode_image(images)
        alone = torch.cat([model.encode_image(image[None]) for image in images])
    torch.testing.assert_close(together, alone, atol=1e-5, rtol=1e-4)


def test_outputs_match_open_clip_built_from_the_same_files(demo, tmp_path):
    """Oracle: open_clip's own factory, given the config as a model config and the raw tensors."""
    model, info = demo
    config = json.loads((DEMO_DIRECTORY / CONFIG_FILE).read_text())
    (tmp_path / "demo-reference.json").write_text(json.dumps(config["model_cfg"]))
    open_clip.add_model_config(tmp_path / "demo-reference.json")
    reference = open_clip.create_model("demo-reference", pretrained=None)
    reference.load_state_dict({k: v.float() for k, v in load_file(DEMO_DIRECTORY / WEIGHTS_FILE).items()})
    reference.eval()
    images = torch.rand(3, 3, info["image_size"], info["image_size"], generator=torch.Generator().manual_seed(0))
    tokens = open_clip.tokenize(["a red sphere", "a bumpy blue and yellow striped vase"], context_length=32)
    with torch.no_grad():
        torch.testing.assert_close(model.encode_image(images), reference.encode_image(images))
        torch.testing.assert_close(model.encode_text(tokens), reference.encode_text(tokens))


@pytest.mark.parametrize("device", DEVICES)
def test_device(device):
    model, _ = load_demo_model(device=device)
    assert next(model.parameters()).device.type == device


def test_invalid_device():
    with pytest.raises(EncoderError, match="device"):
        load_demo_model(device="not-a-device")


def test_flipped_byte_is_a_checksum_error(copied):
    path = copied / WEIGHTS_FILE
    blob = bytearray(path.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    path.write_bytes(bytes(blob))
    with pytest.raises(EncoderError, match=r"corrupted \(sha256") as error:
        load_demo_model(directory=copied)
    assert "\n" not in str(error.value) and "demo_encoder.train" in str(error.value)


def test_truncated_file_is_an_error(copied):
    path = copied / WEIGHTS_FILE
    path.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(EncoderError, match="truncated"):
        load_demo_model(directory=copied)


def test_same_size_garbage_is_an_error(copied):
    path = copied / WEIGHTS_FILE
    path.write_bytes(np.random.default_rng(0).bytes(path.stat().st_size))
    with pytest.raises(EncoderError, match="corrupted"):
        load_demo_model(directory=copied)


def test_missing_weights_and_config(copied):
    (copied / WEIGHTS_FILE).unlink()
    with pytest.raises(EncoderError, match="missing"):
        load_demo_model(directory=copied)
    (copied / CONFIG_FILE).unlink()
    with pytest.raises(EncoderError, match="config .* is missing"):
        load_demo_model(directory=copied)


def test_broken_config(copied):
    (copied / CONFIG_FILE).write_text("{not json")
    with pytest.raises(EncoderError, match="unreadable"):
        load_demo_model(directory=copied)


def test_config_that_does_not_fit_the_weights(copied):
    path = copied / CONFIG_FILE
    config = json.loads(path.read_text())
    config["model_cfg"]["vision_cfg"]["width"] += 8  # still buildable, as a ViT or as a ResNet
    path.write_text(json.dumps(config))
    with pytest.raises(EncoderError, match="do not fit"):
        load_demo_model(directory=copied)


def test_through_load_encoder(demo):
    from text2mesh.encoders import load_encoder

    encoder = load_encoder("demo")
    model, info = demo
    assert encoder.image_size == info["image_size"]
    images = torch.rand(2, 3, 64, 64, generator=torch.Generator().manual_seed(1))
    mean = torch.tensor(info["mean"]).view(1, 3, 1, 1)
    std = torch.tensor(info["std"]).view(1, 3, 1, 1)
    with torch.no_grad():
        expected_image = model.encode_image((images - mean) / std)
        expected_text = model.encode_text(open_clip.tokenize(["a green torus"], context_length=32))
    torch.testing.assert_close(encoder.encode_image(images).detach(), expected_image)
    torch.testing.assert_close(encoder.encode_text(["a green torus"]).detach(), expected_text)
