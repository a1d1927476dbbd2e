"""Scoring views against prompts with onnxruntime sessions over an :func:`export_onnx` directory."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np
import onnxruntime
import torch

from text2mesh.encoders._logs import quiet_package_logs
from text2mesh.encoders.onnx_export import (
    IMAGE_FILE,
    MANIFEST,
    TEXT_FILE,
    default_cache_dir,
    export_onnx,
    is_complete_export,
)
from text2mesh.encoders.preprocess import check_images, check_prompts, fit_images, tokenize_prompts
from text2mesh.errors import EncoderError

__all__ = ["OnnxScorer", "default_providers", "onnx_scorer_for", "QUANTIZED_IMAGE_FILE"]

QUANTIZED_IMAGE_FILE = "image.int8.onnx"


def default_providers() -> list[str]:
    """CUDA (then CPU as fallback) when onnxruntime offers it, else CPU."""
    available = onnxruntime.get_available_providers()
    if "CUDAExecutionProvider" in available:
        return ["CUDAExecutionProvider", "CPUExecutionProvider"]
    return ["CPUExecutionProvider"]


def _quantize(source: Path, target: Path) -> None:
    # onnxruntime.quantization takes about 4 s to import; only --quantized needs it
    from onnxruntime.quantization import QuantType, quantize_dynamic

    partial = target.with_name(f".{target.name}.{os.getpid()}.partial")
    try:
        # Its "please run pre-processing first" advice is optional for dynamic int8 quantization.
        with warnings.catch_warnings(), quiet_package_logs(onnxruntime):
            warnings.simplefilter("ignore")
            quantize_dynamic(str(source), str(partial), weight_type=QuantType.QInt8)
        os.replace(partial, target)
    finally:
        if partial.exists():
            partial.unlink()


def _l2_normalize(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=-1, keepdims=True), 1e-12)


class OnnxScorer:
    """Cosine similarities between images and prompts from an ONNX export, without torch autograd.

    Args:
        directory: an :func:`~text2mesh.encoders.export_onnx` directory.
        providers: onnxruntime execution providers; None picks CUDA when available, else CPU.
        quantized: use the int8 dynamic-quantized image tower (``image.int8.onnx``, made from
            ``image.onnx`` on first use and kept). The text tower stays float32: a prompt is
            embedded once, so quantizing it would cost accuracy and save nothing.
        batch_size: images per onnxruntime call.

    Attributes:
        image_size, embed_dim, context_length, identity, name: from the export's manifest.
        providers: the execution providers the sessions run on.

    Raises:
        EncoderError: the directory is not a complete export, or a session cannot be created.
    """

    def __init__(self, directory: str | os.PathLike, providers: Sequence[str] | None = None,
                 quantized: bool = False, batch_size: int = 32):
        self.directory = Path(directory).expanduser()
        try:
            manifest = json.loads((self.directory / MANIFEST).read_text())
        except (OSError, ValueError):
            raise EncoderError(f"{self.directory} is not an ONNX encoder export (no readable {MANIFEST}); "
                               f"create it with export_onnx") from None
        if not isinstance(batch_size, int) or batch_size < 1:
            raise EncoderError(f"batch_size must be a positive integer, got {batch_size!r}")
        self._manifest = manifest
        self.name = manifest["name"]
        self.identity = manifest["identity"]
        self.image_size = int(manifest["image_size"])
        self.embed_dim = int(manifest["embed_dim"])
        self.context_length = int(manifest["context_length"])
        self.quantized = bool(quantized)
        self.batch_size = batch_size
        image_path = self.directory / IMAGE_FILE
        if self.quantized:
            quantized_path = self.directory / QUANTIZED_IMAGE_FILE
            if not quantized_path.is_file():
                _quantize(image_path, quantized_path)
            image_path = quantized_path
        chosen = list(providers) if providers is not None else default_providers()
        options = onnxruntime.SessionOptions()
        options.log_severity_level = 3  # errors only: the CPU fallback notices are not for users
        try:
            self._image = onnxruntime.InferenceSession(str(image_path), options, providers=chosen)
            self._text = onnxruntime.InferenceSession(str(self.directory / TEXT_FILE), options, providers=chosen)
        except Exception as error:
            reason = (str(error).strip().splitlines() or [type(error).__name__])[0][:200]
            raise EncoderError(f"cannot open the ONNX export in {self.directory}: {reason}") from None
        self.providers = self._image.get_providers()
        self._tokenizer = None
        self._text_cache: dict[str, np.ndarray] = {}

    def __repr__(self) -> str:
        return (f"OnnxScorer(name={self.name!r}, directory='{self.directory}', quantized={self.quantized}, "
                f"providers={self.providers})")

    def _pixels(self, images) -> np.ndarray:

        tensor = torch.from_numpy(np.asarray(images)) if isinstance(images, np.ndarray) else images
        check_images(tensor)
        with torch.no_grad():
            tensor = fit_images(tensor.detach().to("cpu", torch.float32), self.image_size)
        return np.ascontiguousarray(tensor.numpy(), dtype=np.float32)

    def image_embeddings(self, images) -> np.ndarray:
        """Embed images.

        Args:
            images: [B,3,H,W] float in [0, 1], numpy array or torch tensor, any size (fitted like
                :meth:`Encoder.encode_image`).

        Returns:
            [B, D] float32 embeddings, not L2-normalized.
        """
        pixels = self._pixels(images)
        chunks = [self._image.run(None, {"pixels": pixels[start:start + self.batch_size]})[0]
                  for start in range(0, len(pixels), self.batch_size)]
        return np.concatenate(chunks).astype(np.float32, copy=False)

    def _tokenize(self, prompts: list[str]):
        # deferred: open_clip takes about 5 s to import; only loading a CLIP model needs it
        import open_clip


        if self._tokenizer is None:
            spec = self._manifest.get("tokenizer", {})
            if spec.get("kind") == "open_clip":
                self._tokenizer = open_clip.get_tokenizer(spec["model"])
            else:
                self._tokenizer = open_clip.SimpleTokenizer(context_length=self.context_length)
        return tokenize_prompts(self._tokenizer, prompts, self.context_length).numpy()

    def text_embeddings(self, prompts: Sequence[str]) -> np.ndarray:
        """Embed prompts (each distinct prompt once per scorer).

        Args:
            prompts: N strings; longer than the context, they are truncated with a warning.

        Returns:
            [N, D] float32 embeddings, not L2-normalized.
        """

        prompts = check_prompts(prompts)
        missing = list(dict.fromkeys(p for p in prompts if p not in self._text_cache))
        if missing:
            embeddings = self._text.run(None, {"input_ids": self._tokenize(missing)})[0]
            self._text_cache.update(zip(missing, embeddings.astype(np.float32)))
        return np.stack([self._text_cache[p] for p in prompts])

    def score(self, images, texts: Sequence[str]) -> np.ndarray:
        """Cosine similarity of every image with every prompt.

        Args:
            images: [B,3,H,W] float in [0, 1], numpy array or torch tensor.
            texts: T prompts.

        Returns:
            [B, T] float32 numpy array of cosine similarities in [-1, 1].
        """
        text = _l2_normalize(self.text_embeddings(texts))
        image = _l2_normalize(self.image_embeddings(images))
        return (image @ text.T).astype(np.float32)


def onnx_scorer_for(encoder, cache_dir: str | os.PathLike | None = None, *, quantized: bool = False,
                    providers: list[str] | None = None):
    """An :class:`~text2mesh.encoders.OnnxScorer` for ``encoder``, exporting once per weights.

    Args:
        encoder: the encoder to export (its ``identity``, a hash of the weights, is the cache key).
        cache_dir: cache root; None means :func:`default_cache_dir`. The export lives in
            ``<cache_dir>/<identity>/``; a complete one there is reused without exporting.
        quantized: score images with the int8 dynamic-quantized image tower (made once, cached).
        providers: onnxruntime execution providers; None picks CUDA when available, else CPU.

    Returns:
        An OnnxScorer over the cached export.
    """
    root = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    identity = encoder.identity
    final = root / identity
    if not is_complete_export(final, identity):
        root.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=root, prefix=f".{identity}-"))
        try:
            export_onnx(encoder, staging)
            if final.exists():
                shutil.rmtree(final)  # an incomplete or stale export
            try:
                os.replace(staging, final)
            except OSError:
                if not is_complete_export(final, identity):  # not another process finishing first
                    raise
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    return OnnxScorer(final, providers=providers, quantized=quantized)
