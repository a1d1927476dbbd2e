"""Loading CLIP weights from every supported checkpoint format matches open_clip's own outputs."""

from __future__ import annotations

import warnings

import open_clip
import pytest
import torch

from tests.encoders.helpers import CHECKPOINT_FORMATS, checkpoint_suffix, normalized, save_checkpoint
from text2mesh.encoders import load_encoder
from text2mesh.encoders.checkpoints import read_checkpoint
from text2mesh.errors import EncoderError

PROMPTS = ["a vase made of wicker", "a red sphere", "a bumpy stone statue of a horse"]


def _oracle(model: torch.nn.Module, image_size: int, count: int = 3):
    """open_clip's own image and text embeddings for fixed inputs."""
    generator = torch.Generator().manual_seed(1)
    images = torch.rand(count, 3, image_size, image_size, generator=generator)
    tokens = open_clip.get_tokenizer("ViT-B-32", context_length=model.context_length)(PROMPTS[:count])
    with torch.no_grad():
        return images, model.encode_image(normalized(images)), model.encode_text(tokens)


def _half_round_trip(model: torch.nn.Module) -> None:
    # OpenAI ships half-precision weights: the reference is the model with those exact values.
    with torch.no_grad():
        for parameter in model.parameters():
            parameter.copy_(parameter.half().float())


def _check_parity(tmp_path, model, name, pretrained, fmt, image_size):
    if fmt == "openai_state_dict":
        _half_round_trip(model)
    images, image_ref, text_ref = _oracle(model, image_size)
    path = tmp_path / f"weights{checkpoint_suffix(fmt)}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tracing warnings while writing the TorchScript archive
        save_checkpoint(model, path, fmt, image_size)
    encoder = load_encoder(name, pretrained, weights=path)
    assert encoder.source == str(path)
    with torch.no_grad():
        image_out = encoder.encode_image(images)
    text_out = encoder.encode_text(PROMPTS)
    torch.testing.assert_close(image_out, image_ref, atol=1e-5, rtol=0)
    torch.testing.assert_close(text_out, text_ref, atol=1e-5, rtol=0)
    return encoder


@pytest.mark.parametrize("fmt", CHECKPOINT_FORMATS)
def test_tiny_config_parity(tmp_path, tiny_model_name, fmt):
    quick_gelu = fmt.startswith("openai")  # OpenAI's models use QuickGELU
    torch.manual_seed(2)
    model = open_clip.create_model(tiny_model_name, pretrained=None, force_quick_gelu=quick_gelu).eval()
    # A TorchScript archive implies OpenAI's QuickGELU; the other formats load as the plain config.
    pretrained = None
    encoder = _check_parity(tmp_path, model, tiny_model_name, pretrained, fmt, 64)
    assert read_checkpoint(encoder.source).format == {
        "open_clip": "state-dict", "training": "state-dict", "safetensors": "safetensors",
        "openai_torchscript": "openai-torchscript", "openai_state_dict": "openai-state-dict"}[fmt]


@pytest.fixture(scope="module")
def vit_b32_reference():
    """A random ViT-B-32 with OpenAI's architecture (QuickGELU) and half-representable weights,
    so that every format (OpenAI's half-precision one included) must reproduce one oracle."""
    torch.manual_seed(3)
    model = open_clip.create_model("ViT-B-32", pretrained=None, force_quick_gelu=True).eval()
    _half_round_trip(model)
    return model, *_oracle(model, 224, count=2)


@pytest.mark.slow
@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["open_clip", "safetensors", "openai_torchscript", "openai_state_dict"])
def test_vit_b32_parity(tmp_path, vit_b32_reference, fmt):
    model, images, image_ref, text_ref = vit_b32_reference
    path = tmp_path / f"weights{checkpoint_suffix(fmt)}"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        save_checkpoint(model, path, fmt, 224)
    encoder = load_encoder("ViT-B-32", "openai", weights=path)
    assert (encoder.image_size, encoder.embed_dim, encoder.context_length) == (224, 512, 77)
    with torch.no_grad():
        image_out = encoder.encode_image(images)
    torch.testing.assert_close(image_out, image_ref, atol=1e-5, rtol=0)
    torch.testing.assert_close(encoder.encode_text(PROMPTS[:2]), text_ref, atol=1e-5, rtol=0)


def test_quick_gelu_follows_the_tag(tmp_path, tiny_model_name):
    """A plain state dict of a QuickGELU model loaded as the GELU config gives different outputs."""
    torch.manual_seed(4)
    model = open_clip.create_model(tiny_model_name, pretrained=None, force_quick_gelu=True).eval()
    images, image_ref, _ = _oracle(model, 64)
    path = tmp_path / "weights.pt"
    save_checkpoint(model, path, "open_clip", 64)
    with torch.no_grad():
        out = load_encoder(tiny_model_name, None, weights=path).encode_image(images)
    assert (out - image_ref).abs().max() > 1e-3


def test_mismatched_weights_name_the_model(tmp_path, tiny_model_name):
    model = open_clip.create_model(tiny_model_name, pretrained=None)
    path = tmp_path / "tiny.pt"
    save_checkpoint(model, path, "open_clip", 64)
    with pytest.raises(EncoderError, match=r"do not fit CLIP model RN50.*model name") as info:
        load_encoder("RN50", None, weights=path)
    assert "\n" not in str(info.value)


def test_missing_and_dropped_keys_are_reported(tmp_path, tiny_model_name):
    model = open_clip.create_model(tiny_model_name, pretrained=None)
    state = model.state_dict()
    state.pop("ln_final.weight")
    path = tmp_path / "partial.pt"
    torch.save(state, path)
    with pytest.raises(EncoderError, match=r"1 missing \(e\.g\. ln_final\.weight\)"):
        load_encoder(tiny_model_name, None, weights=path)


@pytest.mark.parametrize("content, message", [
    (b"not a checkpoint at all", "cannot read CLIP weights .*: it is not a checkpoint file; expected an open_clip"),
    (b"", "cannot read CLIP weights .*: it is not a checkpoint file; expected"),
])
def test_unreadable_files(tmp_path, tiny_model_name, content, message):
    path = tmp_path / "broken.pt"
    path.write_bytes(content)
    with pytest.raises(EncoderError, match=message):
        load_encoder(tiny_model_name, None, weights=path)


def test_broken_safetensors(tmp_path, tiny_model_name):
    path = tmp_path / "broken.safetensors"
    path.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json}      ")
    with pytest.raises(EncoderError, match="cannot read CLIP weights"):
        load_encoder(tiny_model_name, None, weights=path)


def test_not_a_state_dict(tmp_path, tiny_model_name):
    path = tmp_path / "list.pt"
    torch.save([1, 2, 3], path)
    with pytest.raises(EncoderError, match="holds no state dict"):
        load_encoder(tiny_model_name, None, weights=path)


def test_missing_file(tmp_path, tiny_model_name):
    with pytest.raises(EncoderError, match=r"does not exist; check the --clip-weights path"):
        load_encoder(tiny_model_name, None, weights=tmp_path / "nowhere.pt")


def test_pickles_with_code_are_refused(tmp_path, tiny_model_name):
    """torch.load runs with weights_only=True: a checkpoint that would execute code is not loaded."""
    path = tmp_path / "evil.pt"
    torch.save({"state_dict": {"x": torch.zeros(1)}, "hook": print}, path)
    with pytest.raises(EncoderError, match="cannot read CLIP weights .*could run code; expected"):
        load_encoder(tiny_model_name, None, weights=path)


@pytest.mark.parametrize("fmt, filename", [("safetensors", "open_clip_model.safetensors"),
                                           ("open_clip", "open_clip_pytorch_model.bin")])
def test_hub_repository_folder(tmp_path, tiny_model_name, fmt, filename):
    torch.manual_seed(15)
    model = open_clip.create_model(tiny_model_name, pretrained=None).eval()
    images, image_ref, _ = _oracle(model, 64)
    folder = tmp_path / "CLIP-tiny"
    folder.mkdir()
    (folder / "open_clip_config.json").write_text("{}")
    (folder / "README.md").write_text("model card")
    save_checkpoint(model, folder / filename, fmt, 64)
    encoder = load_encoder(tiny_model_name, None, weights=folder)
    assert encoder.source == str(folder / filename)
    with torch.no_grad():
        torch.testing.assert_close(encoder.encode_image(images), image_ref, atol=1e-5, rtol=0)


def test_folder_without_open_clip_weights(tmp_path, tiny_model_name):
    (tmp_path / "pytorch_model.bin").write_bytes(b"x")
    with pytest.raises(EncoderError, match=r"holds none of open_clip_model\.safetensors"):
        load_encoder(tiny_model_name, None, weights=tmp_path)


def test_transformers_checkpoint_is_named(tmp_path, tiny_model_name):
    path = tmp_path / "model.safetensors"
    from safetensors.torch import save_file

    save_file({"vision_model.embeddings.patch_embedding.weight": torch.zeros(4, 3, 2, 2),
               "text_model.embeddings.token_embedding.weight": torch.zeros(5, 4)}, str(path))
    with pytest.raises(EncoderError, match="Hugging Face transformers CLIPModel, not an open_clip checkpoint"):
        load_encoder(tiny_model_name, None, weights=path)
