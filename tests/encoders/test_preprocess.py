"""Image fitting, normalization and tokenization shared by the torch encoder and the ONNX scorer."""

from __future__ import annotations

import warnings

import open_clip
import pytest
import torch

from text2mesh.encoders.preprocess import check_images, check_prompts, fit_images, normalize_images, tokenize_prompts
from text2mesh.errors import EncoderError


@pytest.mark.parametrize("shape, expected", [((2, 3, 64, 64), (2, 3, 64, 64)), ((1, 3, 200, 120), (1, 3, 64, 64)),
                                             ((3, 3, 17, 90), (3, 3, 64, 64))])
def test_fit_shapes(shape, expected):
    assert fit_images(torch.rand(shape), 64).shape == expected


def test_fit_is_exact_at_the_input_size():
    images = torch.rand(2, 3, 32, 32)
    assert fit_images(images, 32) is images


def test_fit_crops_the_centre():
    """Shortest side already right: only the centre square remains, untouched."""
    centre = torch.rand(1, 3, 32, 32)
    wide = torch.cat([torch.zeros(1, 3, 32, 10), centre, torch.ones(1, 3, 32, 10)], dim=3)
    torch.testing.assert_close(fit_images(wide, 32), centre, rtol=0, atol=0)
    tall = wide.transpose(2, 3)
    torch.testing.assert_close(fit_images(tall, 32), centre.transpose(2, 3), rtol=0, atol=0)


def test_fit_resizes_smoothly():
    # A constant image stays constant; a linear ramp stays a ramp with the same range at half size.
    constant = torch.full((1, 3, 128, 96), 0.25)
    torch.testing.assert_close(fit_images(constant, 48), torch.full((1, 3, 48, 48), 0.25), atol=1e-6, rtol=0)
    ramp = torch.linspace(0, 1, 128).view(1, 1, 1, 128).expand(1, 3, 128, 128)
    half = fit_images(ramp, 64)
    expected = torch.linspace(0, 1, 128).view(-1, 2).mean(dim=1)  # antialiased: box-like averages
    torch.testing.assert_close(half[0, 0, 10, 2:-2], expected[2:-2], atol=2e-3, rtol=0)


def test_fit_and_normalize_gradcheck():
    images = torch.rand(1, 3, 9, 7, dtype=torch.float64, requires_grad=True)
    function = lambda x: normalize_images(fit_images(x, 5), (0.4, 0.5, 0.6), (0.2, 0.3, 0.25))  # noqa: E731
    assert torch.autograd.gradcheck(function, (images,), eps=1e-6, atol=1e-5)


def test_normalize_values():
    images = torch.tensor([0.0, 0.5, 1.0]).view(1, 3, 1, 1)
    out = normalize_images(images, (0.5, 0.5, 0.5), (0.5, 0.25, 0.5))
    torch.testing.assert_close(out.flatten(), torch.tensor([-1.0, 0.0, 1.0]))


@pytest.mark.parametrize("bad, message", [
    ([[0.0]], "must be a torch.Tensor"),
    (torch.rand(3, 8, 8), r"shape \[B,3,H,W\]"),
    (torch.rand(2, 4, 8, 8), r"shape \[B,3,H,W\]"),
    (torch.rand(0, 3, 8, 8), "B >= 1"),
    (torch.zeros(1, 3, 8, 8, dtype=torch.uint8), "floating point"),
])
def test_check_images_rejects(bad, message):
    with pytest.raises(EncoderError, match=message):
        check_images(bad)


@pytest.mark.parametrize("bad, message", [
    ("a red vase", "list of strings"), ([], "at least one"), (["ok", 3], "must be strings"), (None, "list of strings"),
])
def test_check_prompts_rejects(bad, message):
    with pytest.raises(EncoderError, match=message):
        check_prompts(bad)


def test_tokens_match_open_clip_for_short_prompts():
    tokenizer = open_clip.SimpleTokenizer(context_length=77)
    prompts = ["a vase made of wicker", "A Red Sphere!", ""]
    torch.testing.assert_close(tokenize_prompts(tokenizer, prompts, 77), tokenizer(prompts), rtol=0, atol=0)


@pytest.mark.parametrize("words, context", [(20, 16), (15, 16), (14, 16)])
def test_truncation_warns_with_the_count(words, context):
    tokenizer = open_clip.SimpleTokenizer(context_length=context)
    prompt = " ".join(["cat"] * words)  # "cat" is one BPE token
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ids = tokenize_prompts(tokenizer, [prompt], context)
    torch.testing.assert_close(ids, tokenizer([prompt]), rtol=0, atol=0)  # open_clip truncates the same way
    dropped = words + 2 - context
    messages = [str(w.message) for w in caught]
    if dropped > 0:
        noun = "tokens were" if dropped > 1 else "token was"
        assert messages == [f"prompt {prompt[:45] + '...'!r} is {words} tokens long but the encoder reads "
                            f"{context - 2}: the last {dropped} {noun} dropped"]
    else:
        assert messages == []
