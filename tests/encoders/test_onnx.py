"""ONNX export of both towers and the onnxruntime scorer, checked against the torch encoder."""

from __future__ import annotations

import json
import warnings

import numpy as np
import onnx
import pytest
import torch
import torch.nn.functional as F

from tests.common import DEVICES
from text2mesh.encoders import OnnxScorer, export_onnx, load_encoder, onnx_scorer_for
from text2mesh.encoders import onnx_export as onnx_export_module
from text2mesh.encoders import onnx_scorer as onnx_scorer_module
from text2mesh.errors import EncoderError

PROMPTS = ["a vase made of wicker", "a red sphere", "a bumpy stone statue of a horse", "gold", ""]


@pytest.fixture(scope="module")
def exported(tiny_encoder, tmp_path_factory):
    directory = export_onnx(tiny_encoder, tmp_path_factory.mktemp("onnx") / "tiny")
    return directory


@pytest.fixture(scope="module")
def scorer(exported):
    return OnnxScorer(exported)


def test_export_writes_both_towers_and_a_manifest(exported, tiny_encoder):
    assert sorted(p.name for p in exported.iterdir()) == ["encoder.json", "image.onnx", "text.onnx"]
    manifest = json.loads((exported / "encoder.json").read_text())
    assert manifest["identity"] == tiny_encoder.identity
    assert (manifest["image_size"], manifest["embed_dim"], manifest["context_length"]) == (64, 32, 16)
    assert manifest["mean"] == list(tiny_encoder.mean) and manifest["std"] == list(tiny_encoder.std)
    for name, input_name, output_name in (("image.onnx", "pixels", "image_embeds"),
                                          ("text.onnx", "input_ids", "text_embeds")):
        graph = onnx.load(str(exported / name)).graph
        onnx.checker.check_model(onnx.load(str(exported / name)))
        assert [i.name for i in graph.input] == [input_name] and [o.name for o in graph.output] == [output_name]
        assert graph.input[0].type.tensor_type.shape.dim[0].dim_param == "batch"  # dynamic batch axis
        assert graph.output[0].type.tensor_type.shape.dim[0].dim_param == "batch"


@pytest.mark.parametrize("batch, size", [(1, 64), (5, 64), (3, 97), (2, 40)])
def test_image_embeddings_match_torch(scorer, tiny_encoder, batch, size):
    images = torch.rand(batch, 3, size, size, generator=torch.Generator().manual_seed(batch * size))
    with torch.no_grad():
        expected = tiny_encoder.encode_image(images).numpy()
    np.testing.assert_allclose(scorer.image_embeddings(images), expected, atol=1e-4, rtol=0)
    np.testing.assert_allclose(scorer.image_embeddings(images.numpy()), expected, atol=1e-4, rtol=0)


def test_text_embeddings_match_torch(scorer, tiny_encoder):
    long_prompt = " ".join(["wicker"] * 30)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the long prompt is truncated by both, with a warning
        out = scorer.text_embeddings(PROMPTS + [long_prompt])
        expected = tiny_encoder.encode_text(PROMPTS + [long_prompt]).numpy()
    assert out.shape == (6, 32) and out.dtype == np.float32
    np.testing.assert_allclose(out, expected, atol=1e-4, rtol=0)


def test_scores_are_torch_cosines(scorer, tiny_encoder):
    images = torch.rand(7, 3, 64, 64, generator=torch.Generator().manual_seed(3))
    scores = scorer.score(images, PROMPTS[:3])
    with torch.no_grad():
        expected = F.cosine_similarity(tiny_encoder.encode_image(images)[:, None],
                                       tiny_encoder.encode_text(PROMPTS[:3])[None], dim=-1).numpy()
    assert scores.shape == (7, 3) and scores.dtype == np.float32
    np.testing.assert_allclose(scores, expected, atol=1e-5, rtol=0)
    assert np.all(np.abs(scores) <= 1 + 1e-6)


def test_batches_give_the_same_scores(exported):
    images = np.random.default_rng(0).random((9, 3, 64, 64), dtype=np.float32)
    whole = OnnxScorer(exported, batch_size=32).score(images, PROMPTS[:2])
    chunked = OnnxScorer(exported, batch_size=2).score(images, PROMPTS[:2])
    np.testing.assert_allclose(chunked, whole, atol=1e-6, rtol=0)


def test_cpu_is_the_default_provider_here(scorer):
    import onnxruntime

    if "CUDAExecutionProvider" in onnxruntime.get_available_providers():
        assert scorer.providers[0] == "CUDAExecutionProvider"
    else:
        assert scorer.providers == ["CPUExecutionProvider"]


@pytest.mark.parametrize("device", DEVICES)
def test_scorer_for_an_encoder_on_any_device(tiny_model_name, tmp_path, device):
    torch.manual_seed(12)
    encoder = load_encoder(tiny_model_name, None, device=device)
    scorer = onnx_scorer_for(encoder, tmp_path)
    images = torch.rand(2, 3, 64, 64, device=device)
    with torch.no_grad():
        expected = encoder.encode_image(images).cpu().numpy()
    np.testing.assert_allclose(scorer.image_embeddings(images), expected, atol=1e-4, rtol=0)
    assert encoder.model.visual.conv1.weight.device.type == device  # export left the model in place


@pytest.mark.slow
def test_cache_exports_once_per_weights(tiny_model_name, tmp_path, monkeypatch):
    torch.manual_seed(13)
    encoder = load_encoder(tiny_model_name, None)
    first = onnx_scorer_for(encoder, tmp_path)
    assert first.directory == tmp_path / encoder.identity
    stamp = (first.directory / "image.onnx").stat().st_mtime_ns

    def no_export(*args, **kwargs):
        raise AssertionError("exported again")

    monkeypatch.setattr(onnx_scorer_module, "export_onnx", no_export)
    torch.manual_seed(13)
    again = onnx_scorer_for(load_encoder(tiny_model_name, None), tmp_path)  # same weights, new object
    assert again.directory == first.directory
    assert (again.directory / "image.onnx").stat().st_mtime_ns == stamp
    assert [p.name for p in tmp_path.iterdir()] == [encoder.identity]  # no staging left behind
    monkeypatch.undo()
    torch.manual_seed(14)
    other = load_encoder(tiny_model_name, None)
    assert onnx_scorer_for(other, tmp_path).directory == tmp_path / other.identity != first.directory


def test_default_cache_follows_text2mesh_cache(tiny_encoder, exported, tmp_path, monkeypatch):
    import shutil

    monkeypatch.setenv("TEXT2MESH_CACHE", str(tmp_path / "elsewhere"))
    expected = tmp_path / "elsewhere" / "onnx" / tiny_encoder.identity
    shutil.copytree(exported, expected)  # as a previous run would have left it
    monkeypatch.setattr(onnx_scorer_module, "export_onnx", lambda *a, **k: pytest.fail("exported again"))
    assert onnx_scorer_for(tiny_encoder).directory == expected
    monkeypatch.delenv("TEXT2MESH_CACHE")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert onnx_export_module.default_cache_dir() == tmp_path / "home" / ".cache" / "text2mesh" / "onnx"


@pytest.mark.parametrize("damage", ["no_manifest", "other_identity"])
def test_incomplete_or_stale_cache_entry_is_redone(tiny_encoder, exported, tmp_path, damage):
    import shutil

    entry = tmp_path / tiny_encoder.identity
    shutil.copytree(exported, entry)
    (entry / "image.onnx").write_bytes(b"half-written")
    manifest = entry / "encoder.json"
    if damage == "no_manifest":
        manifest.unlink()
    else:
        manifest.write_text(manifest.read_text().replace(tiny_encoder.identity, "0" * 32))
    scorer = onnx_scorer_for(tiny_encoder, tmp_path)
    assert scorer.image_embeddings(torch.rand(1, 3, 64, 64)).shape == (1, 32)
    assert json.loads(manifest.read_text())["identity"] == tiny_encoder.identity


def _random_views(generator: torch.Generator, count: int, size: int) -> torch.Tensor:
    """Smooth random colour fields, standing in for renders of one object from several views."""
    return F.interpolate(torch.rand(count, 3, 4, 4, generator=generator), size=size, mode="bilinear",
                         align_corners=False)


def test_int8_keeps_the_top_view(exported, scorer):
    quantized = OnnxScorer(exported, quantized=True)
    assert (exported / "image.int8.onnx").stat().st_size < 0.6 * (exported / "image.onnx").stat().st_size
    generator = torch.Generator().manual_seed(0)
    batches = 30
    agree = 0
    for _ in range(batches):
        views = _random_views(generator, 8, 64)
        agree += int(np.argmax(scorer.score(views, ["a red vase"])[:, 0]) ==
                     np.argmax(quantized.score(views, ["a red vase"])[:, 0]))
    assert agree / batches >= 0.9
    # int8 changes the numbers a little, not a lot
    views = _random_views(generator, 8, 64)
    difference = np.abs(scorer.score(views, PROMPTS[:2]) - quantized.score(views, PROMPTS[:2]))
    assert 0 < difference.max() < 0.05


def test_not_an_export(tmp_path):
    with pytest.raises(EncoderError, match=r"is not an ONNX encoder export \(no readable encoder\.json\)"):
        OnnxScorer(tmp_path)


def test_broken_model_file_is_a_clear_error(exported, tmp_path):
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(exported, copy)
    (copy / "image.onnx").write_bytes(b"garbage")
    with pytest.raises(EncoderError, match="cannot open the ONNX export"):
        OnnxScorer(copy)


@pytest.mark.parametrize("images, message", [
    (np.zeros((2, 64, 64, 3), np.float32), r"shape \[B,3,H,W\]"),
    (np.zeros((2, 3, 64, 64), np.uint8), "floating point"),
])
def test_bad_images(scorer, images, message):
    with pytest.raises(EncoderError, match=message):
        scorer.score(images, ["x"])


def test_bad_arguments(exported, scorer):
    with pytest.raises(EncoderError, match="prompts must"):
        scorer.score(np.zeros((1, 3, 64, 64), np.float32), "a vase")
    with pytest.raises(EncoderError, match="batch_size must be a positive integer"):
        OnnxScorer(exported, batch_size=0)


def test_failed_export_leaves_no_cache_entry(tiny_encoder, tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("Exporting the operator 'aten::imaginary' is not supported\ndetails")

    monkeypatch.setattr(torch.onnx, "export", broken)
    with pytest.raises(EncoderError, match=r"ONNX export of t2m-test-tiny-vit into .* failed: Exporting the operator") as info:
        onnx_scorer_for(tiny_encoder, tmp_path)
    assert "\n" not in str(info.value)
    assert list(tmp_path.iterdir()) == []
