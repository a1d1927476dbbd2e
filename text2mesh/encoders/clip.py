"""CLIP image and text encoders over open_clip, with frozen weights and differentiable inputs."""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import os
from pathlib import Path
from typing import Sequence

import torch

from text2mesh.devices import resolve_device
from text2mesh.encoders._logs import quiet_package_logs
from text2mesh.encoders.checkpoints import load_into, read_checkpoint
from text2mesh.encoders.demo import load_demo_model
from text2mesh.encoders.patches import embed_patches_by_matmul
from text2mesh.encoders.precision import autocast, resolve_precision
from text2mesh.encoders.preprocess import check_images, check_prompts, fit_images, normalize_images, tokenize_prompts
from text2mesh.encoders.weights import resolve_weights, weight_source
from text2mesh.errors import EncoderError

__all__ = ["Encoder", "load_encoder", "DEMO_NAME"]

DEMO_NAME = "demo"
# OpenAI's CLIP preprocessing constants: open_clip's default when a tag does not set its own.
_OPENAI_MEAN = (0.48145466, 0.4578275, 0.40821073)
_OPENAI_STD = (0.26862954, 0.26130258, 0.27577711)


class Encoder:
    """A frozen CLIP model with its preprocessing: images and prompts in, embeddings out.

    Attributes:
        name: model name ("ViT-B-32", "demo", ...).
        image_size: side of the square input the image tower reads.
        embed_dim: D, the size of the joint embedding.
        context_length: number of token positions the text tower reads.
        mean, std: per-channel normalization of [0, 1] images (RGB order).
        device: where the model lives; outputs are on this device.
        model: the underlying open_clip model (eval mode, ``requires_grad`` off on every parameter).
        source: where the weights came from (a file path, "random initialization", "demo").
        precision: the arithmetic of both towers, "fp32", "fp16" or "bf16" (autocast; the weights
            stay fp32 and the embeddings come out fp32): see :meth:`at_precision`.
    """

    def __init__(self, model: torch.nn.Module, *, name: str, image_size: int, mean: Sequence[float],
                 std: Sequence[float], tokenizer, context_length: int, source: str, config: dict):
        self.model = model.eval().requires_grad_(False)
        embed_patches_by_matmul(self.model)  # the convolution's backward to the renders is 3x slower on a CPU
        self.name = name
        self.image_size = int(image_size)
        self.mean = tuple(float(v) for v in mean)
        self.std = tuple(float(v) for v in std)
        self.context_length = int(context_length)
        self.source = source
        self.device = next(model.parameters()).device
        self.embed_dim = _embed_dim(model)
        self._tokenizer = tokenizer
        self._config = config
        self._text_cache: dict[str, torch.Tensor] = {}
        self.precision = "fp32"

    def at_precision(self, precision: str) -> Encoder:
        """This encoder running at ``precision`` (auto, fp32, fp16, bf16; auto as on its device).

        The copy shares the model and its weights (nothing is converted or loaded); only the text
        embeddings are cached apart, as they depend on the arithmetic. Returns ``self`` when the
        precision is already that one.

        Raises:
            ConfigError: an unknown precision.
        """
        resolved = resolve_precision(precision, self.device)
        if resolved == self.precision:
            return self
        other = copy.copy(self)
        other.precision = resolved
        other._text_cache = {}
        return other

    def __repr__(self) -> str:
        return (f"Encoder(name={self.name!r}, image_size={self.image_size}, embed_dim={self.embed_dim}, "
                f"device={self.device}, source={self.source!r}, precision={self.precision!r})")

    @functools.cached_property
    def identity(self) -> str:
        """Hex digest of the architecture, preprocessing and every weight: equal iff same encoder."""
        digest = hashlib.sha256()
        digest.update(json.dumps(self.describe(), sort_keys=True).encode())
        for key, tensor in sorted(self.model.state_dict().items()):
            tensor = tensor.detach().to("cpu").contiguous().reshape(-1)
            digest.update(f"{key}|{tensor.dtype}|{tuple(tensor.shape)}|".encode())
            digest.update(memoryview(tensor.view(torch.uint8).numpy()) if tensor.numel() else b"")
        return digest.hexdigest()[:32]

    @property
    def tokenizer(self):
        """The open_clip tokenizer of the text tower."""
        return self._tokenizer

    def describe(self) -> dict:
        """The encoder's constants (no weights) as a JSON-ready dict."""
        return {"name": self.name, "image_size": self.image_size, "embed_dim": self.embed_dim,
                "context_length": self.context_length, "mean": list(self.mean), "std": list(self.std),
                "config": self._config}

    def tokenize(self, prompts: Sequence[str]) -> torch.Tensor:
        """[N, context_length] int64 token ids on the CPU; warns when a prompt is truncated."""
        return tokenize_prompts(self._tokenizer, check_prompts(prompts), self.context_length)

    def preprocess(self, images: torch.Tensor) -> torch.Tensor:
        """Fit [B,3,H,W] images in [0, 1] to the model's input and normalize, differentiably.

        Returns:
            [B,3,image_size,image_size] float32 on the encoder's device.
        """
        check_images(images)
        images = images.to(device=self.device, dtype=torch.float32)
        return normalize_images(fit_images(images, self.image_size), self.mean, self.std)

    def encode_image(self, images: torch.Tensor) -> torch.Tensor:
        """Embed images.

        Args:
            images: [B,3,H,W] float tensor in [0, 1], any size (shortest side resized to
                ``image_size`` with antialiased bicubic, then centre-cropped).

        Returns:
            [B, D] float32 embeddings on ``device``, not L2-normalized, differentiable w.r.t.
            ``images`` (the weights stay frozen); computed at :attr:`precision`.
        """
        inputs = self.preprocess(images)  # resized and normalized in fp32
        with autocast(self.precision, self.device):
            return self.model.encode_image(inputs).float()

    def encode_text(self, prompts: Sequence[str]) -> torch.Tensor:
        """Embed prompts, computing each distinct prompt once per encoder.

        Args:
            prompts: N strings; longer than the context, they are truncated with a warning.

        Returns:
            [N, D] float32 embeddings on ``device``, not L2-normalized, without gradient.
        """
        prompts = check_prompts(prompts)
        missing = list(dict.fromkeys(p for p in prompts if p not in self._text_cache))
        if missing:
            ids = self.tokenize(missing).to(self.device)
            with torch.no_grad(), autocast(self.precision, self.device):
                embeddings = self.model.encode_text(ids).float()
            self._text_cache.update(zip(missing, embeddings))
        return torch.stack([self._text_cache[p] for p in prompts])


def _embed_dim(model: torch.nn.Module) -> int:
    output_dim = getattr(getattr(model, "visual", None), "output_dim", None)
    if isinstance(output_dim, int):
        return output_dim
    projection = getattr(model, "text_projection", None)
    if isinstance(projection, torch.Tensor):
        return int(projection.shape[-1])
    raise EncoderError(f"cannot tell the embedding size of {type(model).__name__}; use an open_clip CLIP model")


def _first_line(error: BaseException) -> str:
    lines = str(error).strip().splitlines()
    return lines[0][:200] if lines else type(error).__name__


def _square_size(size) -> int:
    if isinstance(size, (tuple, list)):
        if len(size) != 2 or size[0] != size[1]:
            raise EncoderError(f"only square image inputs are supported, the model reads {tuple(size)}")
        size = size[0]
    return int(size)


def _load_demo(weights, device: torch.device) -> Encoder:
    if weights is not None:
        raise EncoderError("--clip-weights cannot be used with the demo encoder; drop one of the two")
    # deferred: open_clip takes about 5 s to import; only loading a CLIP model needs it
    import open_clip

    model, info = load_demo_model(device=str(device))
    context_length = int(info["context_length"])
    return Encoder(model.to(device), name=DEMO_NAME, image_size=_square_size(info["image_size"]),
                   mean=info["mean"], std=info["std"],
                   tokenizer=open_clip.SimpleTokenizer(context_length=context_length),
                   context_length=context_length, source="demo",
                   config={"demo": {k: v for k, v in info.items() if isinstance(v, (int, float, str, list, tuple))}})


def load_encoder(name: str = "ViT-B-32", pretrained: str | None = "openai", *,
                 weights: str | os.PathLike | None = None, device: str | torch.device = "cpu",
                 flag: str = "--encoder", precision: str = "fp32") -> Encoder:
    """Load a CLIP encoder with frozen weights.

    Args:
        name: an open_clip model name (``open_clip.list_models()``, e.g. "ViT-B-32"), or "demo"
            for the built-in offline demo encoder.
        pretrained: open_clip pretrained tag (e.g. "openai", "laion2b_s34b_b79k"). Its weights
            are looked up locally (``$TEXT2MESH_WEIGHTS``, open_clip's caches) and downloaded only
            when online. With ``weights``, it says what the file was trained as, which sets
            QuickGELU and the normalization constants. None: random initialization (for timing
            and tests), or the model's plain config when ``weights`` is given.
        weights: a local checkpoint file (open_clip state dict or training checkpoint, OpenAI
            TorchScript archive or state dict, safetensors) or a folder downloaded from an
            open_clip repository of the Hugging Face hub; overrides the tag's download.
        device: torch device for the model and its outputs.
        flag: the command-line option that chose this encoder, named in the messages (e.g.
            ``--eval-encoder`` for the evaluation encoder).
        precision: the towers' arithmetic (:meth:`Encoder.at_precision`): fp32, fp16, bf16, or
            auto (fp16 on CUDA, bf16 on CPUs with bf16 instructions, fp32 otherwise).

    Returns:
        An :class:`Encoder` in eval mode with ``requires_grad`` off on every parameter.

    Raises:
        EncoderError: unknown model or tag, unreadable or mismatched weights, weights not found
            and not downloadable (one line naming where we looked and the ``--encoder demo`` way).
    """
    if not isinstance(name, str) or not name:
        raise EncoderError(f"encoder name must be a non-empty string, got {name!r}")
    device = resolve_device(device)
    resolve_precision(precision, device)  # a bad name is refused before the slow load
    if name == DEMO_NAME:
        return _load_demo(weights, device).at_precision(precision)
    # deferred: open_clip takes about 5 s to import; only loading a CLIP model needs it
    import open_clip

    # deferred: open_clip takes about 5 s to import; only loading a CLIP model needs it
    from open_clip.pretrained import get_pretrained_cfg, list_pretrained_tags_by_model

    if open_clip.get_model_config(name) is None:
        raise EncoderError(f"unknown CLIP model {name!r}; use one of open_clip's models "
                           f"(e.g. ViT-B-32, ViT-B-16, ViT-L-14, RN50) or {flag} demo")
    tag_config = get_pretrained_cfg(name, pretrained) if pretrained else {}
    if pretrained and not tag_config:
        if weights is None and Path(pretrained).expanduser().is_file():
            weights, pretrained = pretrained, None  # open_clip's convention: a path as the tag
        else:
            # Also with --clip-weights: the tag decides QuickGELU and normalization, so a typo
            # would silently change the model.
            tags = ", ".join(list_pretrained_tags_by_model(name)) or "none"
            raise EncoderError(f"unknown pretrained tag {pretrained!r} for {name}; known tags: {tags}; "
                               f"or pass --clip-weights FILE")
    if weights is None and tag_config:
        weights = resolve_weights(weight_source(name, pretrained, tag_config), flag)
    checkpoint = read_checkpoint(weights) if weights is not None else None
    quick_gelu = bool(tag_config.get("quick_gelu", False)) or bool(checkpoint and checkpoint.is_openai)
    with quiet_package_logs(open_clip):
        try:
            # pretrained_text=False: no separate text-tower download, the checkpoint holds all weights.
            model = open_clip.create_model(name, pretrained=None, force_quick_gelu=quick_gelu, device="cpu",
                                           pretrained_text=False)
        except Exception as error:  # e.g. a Hugging Face text tower whose config cannot be fetched offline
            raise EncoderError(f"cannot build CLIP model {name}: {_first_line(error)}") from None
    if checkpoint is not None:
        load_into(model, checkpoint, name)
    model = model.float().to(device)
    preprocess_cfg = getattr(model.visual, "preprocess_cfg", {}) or {}
    mean = tag_config.get("mean") or preprocess_cfg.get("mean") or _OPENAI_MEAN
    std = tag_config.get("std") or preprocess_cfg.get("std") or _OPENAI_STD
    image_size = _square_size(preprocess_cfg.get("size") or model.visual.image_size)
    try:
        tokenizer = open_clip.get_tokenizer(name)
    except Exception as error:
        raise EncoderError(f"cannot load the tokenizer of {name}: {_first_line(error)}") from None
    context_length = int(getattr(tokenizer, "context_length", None) or model.context_length)
    return Encoder(model, name=name, image_size=image_size, mean=mean, std=std, tokenizer=tokenizer,
                   context_length=context_length,
                   source=str(checkpoint.path) if checkpoint else "random initialization",
                   config={"open_clip": name, "quick_gelu": quick_gelu}).at_precision(precision)
