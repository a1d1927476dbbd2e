"""Image and text preprocessing shared by the torch encoder and the ONNX scorer.

Images are fitted to the encoder the way CLIP's own preprocessing does it (shortest side resized
to the input size, then a centre crop), but with differentiable torch ops so that gradients reach
the renders. Prompts are tokenized with open_clip's tokenizer; prompts longer than the context are
truncated with a warning that says how many tokens were lost.
"""

from __future__ import annotations

import warnings
from typing import Sequence

import torch
import torch.nn.functional as F

from text2mesh.errors import EncoderError

__all__ = ["check_images", "fit_images", "normalize_images", "check_prompts", "tokenize_prompts"]


def check_images(images: torch.Tensor, what: str = "images") -> None:
    """Raise EncoderError unless ``images`` is a float tensor [B,3,H,W] with B >= 1."""
    if not isinstance(images, torch.Tensor):
        raise EncoderError(f"{what} must be a torch.Tensor [B,3,H,W], got {type(images).__name__}")
    if images.ndim != 4 or images.shape[1] != 3 or images.shape[0] < 1 or min(images.shape[2:]) < 1:
        raise EncoderError(f"{what} must have shape [B,3,H,W] with B >= 1, got {list(images.shape)}")
    if not images.is_floating_point():
        raise EncoderError(f"{what} must be floating point with values in [0, 1], got {images.dtype}")


def fit_images(images: torch.Tensor, image_size: int) -> torch.Tensor:
    """Resize the shortest side to ``image_size`` and centre-crop to a square, differentiably.

    Args:
        images: [B,3,H,W] float tensor in [0, 1].
        image_size: side of the square output.

    Returns:
        [B,3,image_size,image_size] tensor of the same dtype. Inputs already at that size are
        returned unchanged (no resampling), so renders made at the encoder's size are exact.
    """
    height, width = images.shape[-2:]
    if height == image_size and width == image_size:
        return images
    scale = image_size / min(height, width)
    new_height = max(image_size, round(height * scale))
    new_width = max(image_size, round(width * scale))
    if (new_height, new_width) != (height, width):
        # Bicubic with antialiasing is closest to the PIL bicubic resize that CLIP was trained with;
        # antialias matters when renders are larger than the encoder input.
        images = F.interpolate(images, size=(new_height, new_width), mode="bicubic",
                               align_corners=False, antialias=True)
    top = (new_height - image_size) // 2
    left = (new_width - image_size) // 2
    return images[..., top:top + image_size, left:left + image_size]


def normalize_images(images: torch.Tensor, mean: Sequence[float], std: Sequence[float]) -> torch.Tensor:
    """Per-channel ``(images - mean) / std`` for [B,3,H,W] images; differentiable."""
    mean_t = torch.as_tensor(mean, dtype=images.dtype, device=images.device).view(1, 3, 1, 1)
    std_t = torch.as_tensor(std, dtype=images.dtype, device=images.device).view(1, 3, 1, 1)
    return (images - mean_t) / std_t


def check_prompts(prompts: Sequence[str]) -> list[str]:
    """Return ``prompts`` as a list, raising EncoderError unless it is a non-empty list of strings."""
    if isinstance(prompts, str) or not isinstance(prompts, (list, tuple)):
        raise EncoderError(f"prompts must be a list of strings, got {type(prompts).__name__}")
    if not prompts:
        raise EncoderError("prompts must hold at least one string, got an empty list")
    for prompt in prompts:
        if not isinstance(prompt, str):
            raise EncoderError(f"prompts must be strings, got {type(prompt).__name__}: {prompt!r}")
    return list(prompts)


def tokenize_prompts(tokenizer, prompts: Sequence[str], context_length: int) -> torch.Tensor:
    """Tokenize prompts to [N, context_length] int64 ids, warning about truncated prompts.

    Args:
        tokenizer: an open_clip tokenizer (``open_clip.SimpleTokenizer`` or compatible).
        prompts: N strings.
        context_length: number of token positions the text tower reads.

    Returns:
        [N, context_length] int64 token ids (start token, text, end token, zero padding).
    """
    encode = getattr(tokenizer, "encode", None)
    sot = getattr(tokenizer, "sot_token_id", None)
    eot = getattr(tokenizer, "eot_token_id", None)
    if encode is None or sot is None or eot is None:
        # A tokenizer of another kind (e.g. Hugging Face): it truncates by itself.
        return tokenizer(list(prompts), context_length=context_length).long()
    ids = torch.zeros(len(prompts), context_length, dtype=torch.long)
    for row, prompt in enumerate(prompts):
        tokens = [sot] + list(encode(prompt)) + [eot]
        if len(tokens) > context_length:
            dropped = len(tokens) - context_length
            warnings.warn(
                f"prompt {_shorten(prompt)!r} is {len(tokens) - 2} tokens long but the encoder reads "
                f"{context_length - 2}: the last {dropped} "
                f"{'tokens were' if dropped != 1 else 'token was'} dropped",
                UserWarning,
                stacklevel=3,
            )
            tokens = tokens[:context_length - 1] + [eot]
        ids[row, :len(tokens)] = torch.tensor(tokens, dtype=torch.long)
    return ids


def _shorten(text: str, limit: int = 48) -> str:
    return text if len(text) <= limit else text[:limit - 3] + "..."
