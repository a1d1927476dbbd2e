"""A ViT's patch embedding as one matrix product.

The image tower of a ViT cuts the image into ``p x p`` patches with a convolution whose kernel is its
stride. On a CPU, the backward of that convolution to its input (what training needs: the gradient
reaches the renders) costs 0.46-0.72 s of a ViT-B/32 iteration on 45 images, 5-7 times the
arithmetic it does. The same map written as a reshape and one matrix product costs 0.21-0.30 s
forward and backward together (``bench/iteration.py`` profile, 2 threads). The products sum in
another order: the embeddings differ from the convolution's in the last bits (about 5e-6 of 1.7 at
the patch embedding of random ViT-B/32 weights). An ONNX export keeps the convolution.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["PatchEmbedding", "embed_patches_by_matmul"]


class PatchEmbedding(nn.Module):
    """The convolution ``conv`` (kernel = stride, no padding, bias, dilation or groups) as a matrix product.

    It keeps ``conv``'s weight as its own ``weight``, so the model's state dict is unchanged.

    Args:
        conv: the patch convolution, [D, C, p, p] weight.
    """

    def __init__(self, conv: nn.Conv2d):
        super().__init__()
        if not is_patch_convolution(conv):
            raise ValueError(f"not a patch convolution (kernel = stride, no padding or bias): {conv}")
        self.weight = conv.weight
        self.patch = int(conv.kernel_size[0])

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """[B, C, H, W] images to [B, D, H // p, W // p] patch embeddings (a remainder row or column is
        dropped, as the convolution drops it)."""
        p = self.patch
        if torch.onnx.is_in_onnx_export():  # an exported graph keeps its Conv (which int8 quantization leaves exact)
            return nn.functional.conv2d(images, self.weight, stride=p)
        batch, channels, height, width = images.shape
        rows, columns = height // p, width // p
        images = images[:, :, :rows * p, :columns * p]
        patches = images.reshape(batch, channels, rows, p, columns, p).permute(0, 2, 4, 1, 3, 5)
        flat = patches.reshape(batch * rows * columns, channels * p * p)
        embedded = flat @ self.weight.reshape(self.weight.shape[0], -1).t()
        return embedded.reshape(batch, rows, columns, -1).permute(0, 3, 1, 2)


def is_patch_convolution(module: nn.Module) -> bool:
    """Whether ``module`` is a square convolution whose kernel is its stride, without padding or bias."""
    return (isinstance(module, nn.Conv2d) and module.bias is None and module.groups == 1
            and module.kernel_size[0] == module.kernel_size[1] == module.stride[0] == module.stride[1]
            and module.padding in ((0, 0), "valid") and module.dilation == (1, 1)
            and module.padding_mode == "zeros")


def embed_patches_by_matmul(model: nn.Module) -> bool:
    """Replace the image tower's patch convolution (``model.visual.conv1`` of open_clip's ViTs) by a
    :class:`PatchEmbedding` in place; other towers (ResNets) are left alone.

    Returns:
        Whether it was replaced.
    """
    visual = getattr(model, "visual", None)
    conv = getattr(visual, "conv1", None)
    if conv is None or not is_patch_convolution(conv):
        return False
    visual.conv1 = PatchEmbedding(conv)
    return True
