"""The torch CLIP encoder: preprocessing inside, frozen weights, per-prompt text cache, identity."""

from __future__ import annotations

import warnings

import open_clip
import pytest
import torch

from tests.common import DEVICES
from tests.encoders.helpers import normalized
from text2mesh.encoders import Encoder, load_encoder
from text2mesh.encoders import clip as clip_module
from text2mesh.errors import ConfigError, EncoderError, Text2MeshError


def test_smoke_and_attributes(tiny_encoder):
    assert isinstance(tiny_encoder, Encoder)
    assert (tiny_encoder.image_size, tiny_encoder.embed_dim, tiny_encoder.context_length) == (64, 32, 16)
    assert tiny_encoder.device == torch.device("cpu")
    assert tiny_encoder.source == "random initialization"
    assert "t2m-test-tiny-vit" in repr(tiny_encoder)


def test_weights_are_frozen_and_in_eval(tiny_encoder):
    assert not tiny_encoder.model.training
    assert all(not p.requires_grad for p in tiny_encoder.model.parameters())


@pytest.mark.parametrize("device", DEVICES)
def test_image_embeddings_match_open_clip(tiny_model_name, device):
    torch.manual_seed(5)
    encoder = load_encoder(tiny_model_name, None, device=device)
    images = torch.rand(4, 3, 64, 64)
    out = encoder.encode_image(images.to(device))
    assert out.shape == (4, 32) and out.dtype == torch.float32 and out.device.type == device
    with torch.no_grad():
        expected = encoder.model.encode_image(normalized(images).to(device))
    torch.testing.assert_close(out, expected, atol=1e-5, rtol=0)


def test_embeddings_are_not_normalized(tiny_encoder):
    norms = tiny_encoder.encode_image(torch.rand(3, 3, 64, 64)).norm(dim=-1)
    assert not torch.allclose(norms, torch.ones_like(norms), atol=1e-3)


def test_input_gradients_flow_and_weights_get_none(tiny_encoder):
    images = torch.rand(2, 3, 80, 80, requires_grad=True)
    tiny_encoder.encode_image(images).pow(2).sum().backward()
    assert images.grad is not None and images.grad.abs().sum() > 0 and torch.isfinite(images.grad).all()
    assert all(p.grad is None for p in tiny_encoder.model.parameters())


def test_input_gradient_matches_finite_differences(tiny_encoder):
    """Directional derivative of one embedding entry, autograd vs central differences (float32)."""
    torch.manual_seed(6)
    images = torch.rand(1, 3, 64, 64)
    direction = torch.randn_like(images)
    images.requires_grad_(True)
    tiny_encoder.encode_image(images)[0, 3].backward()
    analytic = (images.grad * direction).sum()
    step = 1e-2
    with torch.no_grad():
        plus = tiny_encoder.encode_image(images + step * direction)[0, 3]
        minus = tiny_encoder.encode_image(images - step * direction)[0, 3]
    numeric = (plus - minus) / (2 * step)
    torch.testing.assert_close(analytic, numeric, rtol=2e-2, atol=2e-3)


def test_any_image_size_is_fitted(tiny_encoder):
    """A wide image embeds like its centre square; a constant image like the same colour at any size."""
    centre = torch.rand(1, 3, 64, 64)
    wide = torch.cat([torch.rand(1, 3, 64, 20), centre, torch.rand(1, 3, 64, 20)], dim=3)
    with torch.no_grad():
        torch.testing.assert_close(tiny_encoder.encode_image(wide), tiny_encoder.encode_image(centre))
        big = tiny_encoder.encode_image(torch.full((1, 3, 300, 200), 0.3))
        small = tiny_encoder.encode_image(torch.full((1, 3, 64, 64), 0.3))
    torch.testing.assert_close(big, small, atol=1e-5, rtol=0)


def test_text_embeddings_match_open_clip(tiny_encoder):
    prompts = ["a vase made of wicker", "a red sphere", "a vase made of wicker"]
    out = tiny_encoder.encode_text(prompts)
    tokens = open_clip.SimpleTokenizer(context_length=16)(prompts)
    with torch.no_grad():
        expected = tiny_encoder.model.encode_text(tokens)
    assert out.shape == (3, 32) and out.dtype == torch.float32 and not out.requires_grad
    torch.testing.assert_close(out, expected, atol=1e-5, rtol=0)


def test_text_is_computed_once_per_prompt(tiny_model_name, monkeypatch):
    encoder = load_encoder(tiny_model_name, None)
    calls = []
    original = encoder.model.encode_text
    monkeypatch.setattr(encoder.model, "encode_text", lambda ids: calls.append(len(ids)) or original(ids))
    first = encoder.encode_text(["a", "b", "a"])
    second = encoder.encode_text(["b", "c"])
    assert calls == [2, 1]
    torch.testing.assert_close(first[1], second[0], rtol=0, atol=0)


def test_long_prompt_warns_how_many_tokens_were_dropped(tiny_encoder):
    prompt = " ".join(["stone"] * 20)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tiny_encoder.encode_text([prompt + " again"])
    assert len(caught) == 1 and "is 21 tokens long but the encoder reads 14: the last 7 tokens were dropped" in str(caught[0].message)


def test_identity_is_a_hash_of_the_weights(tiny_model_name, tmp_path):
    torch.manual_seed(7)
    first = load_encoder(tiny_model_name, None)
    torch.manual_seed(7)
    same = load_encoder(tiny_model_name, None)
    torch.manual_seed(8)
    other = load_encoder(tiny_model_name, None)
    assert first.identity == same.identity != other.identity
    assert len(first.identity) == 32 and int(first.identity, 16) >= 0
    path = tmp_path / "w.pt"
    torch.save(first.model.state_dict(), path)
    assert load_encoder(tiny_model_name, None, weights=path).identity == first.identity


@pytest.mark.parametrize("kwargs, message", [
    ({"name": "ViT-Q-99"}, r"unknown CLIP model 'ViT-Q-99'.*--encoder demo"),
    ({"name": ""}, "non-empty string"),
    ({"name": "ViT-B-32", "pretrained": "no-such-tag"}, r"unknown pretrained tag 'no-such-tag' for ViT-B-32; known tags: openai"),
    ({"name": "ViT-B-32", "device": "tpu:7"}, "--device 'tpu:7' is not a device"),
])
def test_bad_arguments(kwargs, message):
    with pytest.raises(Text2MeshError, match=message):
        load_encoder(**kwargs)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the message on machines without CUDA")
def test_cuda_without_cuda_is_a_clear_error(tiny_model_name):
    with pytest.raises(ConfigError, match="CUDA is not available here; use --device cpu"):
        load_encoder(tiny_model_name, None, device="cuda")


def test_demo_cannot_take_clip_weights(tmp_path):
    with pytest.raises(EncoderError, match="cannot be used with the demo encoder"):
        load_encoder("demo", weights=tmp_path / "x.pt")


def test_demo_name_wraps_the_demo_model(tiny_model_name, monkeypatch):
    """load_encoder("demo") takes the model, input size, normalization and context from load_demo_model."""

    torch.manual_seed(9)
    model = open_clip.create_model(tiny_model_name, pretrained=None).eval().requires_grad_(False)
    info = {"name": "demo", "image_size": 64, "mean": (0.5, 0.4, 0.3), "std": (0.2, 0.25, 0.3),
            "context_length": 16, "sha256": "ab" * 32}
    devices = []
    monkeypatch.setattr(clip_module, "load_demo_model", lambda device="cpu", **kw: devices.append(device) or (model, info))
    encoder = load_encoder("demo", device="cpu")
    assert devices == ["cpu"]
    assert (encoder.name, encoder.image_size, encoder.context_length, encoder.source) == ("demo", 64, 16, "demo")
    assert encoder.mean == (0.5, 0.4, 0.3) and encoder.std == (0.2, 0.25, 0.3)
    images = torch.rand(2, 3, 64, 64)
    with torch.no_grad():
        expected = model.encode_image(normalized(images, info["mean"], info["std"]))
        torch.testing.assert_close(encoder.encode_image(images), expected, atol=1e-6, rtol=0)
        tokens = open_clip.tokenize(["a red sphere"], context_length=16)
        torch.testing.assert_close(encoder.encode_text(["a red sphere"]), model.encode_text(tokens), atol=1e-6, rtol=0)


def test_unknown_tag_is_refused_with_weights_too(tiny_model_name, tmp_path):
    path = tmp_path / "w.pt"
    torch.save(open_clip.create_model(tiny_model_name, pretrained=None).state_dict(), path)
    with pytest.raises(EncoderError, match=r"unknown pretrained tag 'opnai' for t2m-test-tiny-vit; known tags: none"):
        load_encoder(tiny_model_name, "opnai", weights=path)


def test_a_path_as_the_tag_is_a_weights_file(tiny_model_name, tmp_path):
    torch.manual_seed(10)
    model = open_clip.create_model(tiny_model_name, pretrained=None).eval()
    path = tmp_path / "w.pt"
    torch.save(model.state_dict(), path)
    encoder = load_encoder(tiny_model_name, str(path))
    assert encoder.source == str(path)
    images = torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(encoder.encode_image(images), model.encode_image(normalized(images)),
                                   atol=1e-5, rtol=0)
