"""The patch embedding as a matrix product: the convolution's values and gradients, on ViTs only."""

import open_clip
import pytest
import torch

from text2mesh.encoders import load_encoder
from text2mesh.encoders.patches import PatchEmbedding, embed_patches_by_matmul, is_patch_convolution


def _convolution(channels=3, width=8, patch=4):
    torch.manual_seed(0)
    return torch.nn.Conv2d(channels, width, patch, patch, bias=False)


@pytest.mark.parametrize("size", [(16, 16), (18, 13)])  # a remainder row and column are dropped, as conv drops them
def test_values_and_gradients_are_the_convolution_s(size):
    conv = _convolution()
    patches = PatchEmbedding(conv)
    images = torch.rand(2, 3, *size, dtype=torch.float64, requires_grad=True)
    conv64, patches64 = conv.double(), PatchEmbedding(conv.double())
    expected = conv64(images)
    got = patches64(images)
    assert got.shape == expected.shape
    torch.testing.assert_close(got, expected, rtol=1e-12, atol=1e-12)
    weights = torch.rand_like(expected)
    (grad_expected,) = torch.autograd.grad((expected * weights).sum(), images)
    (grad_got,) = torch.autograd.grad((got * weights).sum(), images)
    torch.testing.assert_close(grad_got, grad_expected, rtol=1e-12, atol=1e-12)
    assert patches.weight is conv.weight


def test_gradcheck_through_the_patches():
    patches = PatchEmbedding(_convolution(channels=2, width=3, patch=2).double())
    images = torch.rand(1, 2, 4, 6, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(patches, (images,))


def test_only_a_patch_convolution_is_replaced():
    assert is_patch_convolution(_convolution())
    for other in (torch.nn.Conv2d(3, 8, 3, 2, bias=False), torch.nn.Conv2d(3, 8, 4, 4, bias=True),
                  torch.nn.Conv2d(3, 8, 4, 4, padding=1, bias=False), torch.nn.Linear(3, 8)):
        assert not is_patch_convolution(other)
    with pytest.raises(ValueError, match="not a patch convolution"):
        PatchEmbedding(torch.nn.Conv2d(3, 8, 3, 2))
    resnet = open_clip.create_model("RN50", pretrained=None)
    assert not embed_patches_by_matmul(resnet) and isinstance(resnet.visual.conv1, torch.nn.Conv2d)


def test_a_vit_encoder_embeds_as_open_clip_s_own_model_and_keeps_its_state_dict():
    torch.manual_seed(3)
    reference = open_clip.create_model("ViT-B-32", pretrained=None).eval()
    encoder = load_encoder("ViT-B-32", None)
    encoder.model.load_state_dict(reference.state_dict())
    assert isinstance(encoder.model.visual.conv1, PatchEmbedding)
    assert set(encoder.model.state_dict()) == set(reference.state_dict())
    images = torch.rand(3, 3, 224, 224)
    with torch.no_grad():
        ours = encoder.model.encode_image(images)
        theirs = reference.encode_image(images)
    torch.testing.assert_close(ours, theirs, atol=1e-5, rtol=0)  # the sums' order: last bits only
