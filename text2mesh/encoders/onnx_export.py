"""Exporting an encoder's image and text towers to ONNX, with an on-disk cache keyed by weights.

An export directory holds:

- ``image.onnx``: ``pixels`` float32 [batch,3,S,S] in [0, 1] -> ``image_embeds`` [batch,D]
  (normalization by the model's mean/std is inside the graph; resizing is the scorer's job);
- ``text.onnx``: ``input_ids`` int64 [batch,context_length] -> ``text_embeds`` [batch,D];
- ``encoder.json``: the encoder's identity and preprocessing constants, written last, so a
  directory with it is a complete export.
"""

from __future__ import annotations

import json
import os
import tempfile
import warnings
from pathlib import Path

import torch

from text2mesh.encoders.preprocess import normalize_images
from text2mesh.errors import EncoderError

__all__ = ["MANIFEST", "IMAGE_FILE", "TEXT_FILE", "FORMAT_VERSION", "export_onnx", "default_cache_dir",
           "is_complete_export"]

MANIFEST = "encoder.json"
IMAGE_FILE = "image.onnx"
TEXT_FILE = "text.onnx"
FORMAT_VERSION = 1
CACHE_ENV = "TEXT2MESH_CACHE"
_OPSET = 17


class _ImageTower(torch.nn.Module):
    def __init__(self, encoder):
        super().__init__()
        self.model = encoder.model
        self.mean, self.std = encoder.mean, encoder.std

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        return self.model.encode_image(normalize_images(pixels, self.mean, self.std))


class _TextTower(torch.nn.Module):
    def __init__(self, encoder):
        super().__init__()
        self.model = encoder.model

    def forward(self, input_ids: torch.Tensor) -> torch.Tensor:
        return self.model.encode_text(input_ids)


def _export(module: torch.nn.Module, example: torch.Tensor, path: Path, input_name: str, output_name: str) -> None:
    fastpath = torch.backends.mha.get_fastpath_enabled()
    # Frozen nn.MultiheadAttention in eval mode takes a fused kernel that has no ONNX form.
    torch.backends.mha.set_fastpath_enabled(False)
    try:
        with warnings.catch_warnings():
            # The TorchScript-based exporter is deprecated in favour of torch.export, but it handles
            # open_clip's towers (attention masks, argmax pooling) reliably and quickly.
            warnings.simplefilter("ignore")
            torch.onnx.export(module, (example,), str(path), input_names=[input_name], output_names=[output_name],
                              dynamic_axes={input_name: {0: "batch"}, output_name: {0: "batch"}},
                              opset_version=_OPSET, do_constant_folding=True, dynamo=False)
    finally:
        torch.backends.mha.set_fastpath_enabled(fastpath)


def _manifest(encoder) -> dict:
    description = encoder.describe()
    return {"format_version": FORMAT_VERSION, "identity": encoder.identity, "name": encoder.name,
            "image_size": encoder.image_size, "embed_dim": encoder.embed_dim,
            "context_length": encoder.context_length, "mean": list(encoder.mean), "std": list(encoder.std),
            "tokenizer": _tokenizer_spec(encoder), "config": description["config"],
            "image_file": IMAGE_FILE, "text_file": TEXT_FILE,
            "image_input": "pixels", "text_input": "input_ids"}


def _tokenizer_spec(encoder) -> dict:
    # deferred: open_clip takes about 5 s to import; only loading a CLIP model needs it
    import open_clip

    if isinstance(encoder.tokenizer, open_clip.SimpleTokenizer):
        return {"kind": "open_clip_simple", "context_length": encoder.context_length}
    return {"kind": "open_clip", "model": encoder.name, "context_length": encoder.context_length}


def export_onnx(encoder, directory: str | os.PathLike) -> Path:
    """Write ``image.onnx``, ``text.onnx`` and ``encoder.json`` for ``encoder`` into ``directory``.

    Args:
        encoder: a :class:`~text2mesh.encoders.Encoder` (exported from a CPU copy of its model).
        directory: created if missing; files already there are replaced, each atomically.

    Returns:
        The directory as a Path.

    Raises:
        EncoderError: the export failed (the directory is left without a manifest).
    """
    directory = Path(directory).expanduser()
    directory.mkdir(parents=True, exist_ok=True)
    manifest = directory / MANIFEST
    if manifest.exists():
        manifest.unlink()  # the directory stops counting as complete until the new export finishes
    was_device = encoder.device
    model_cpu = encoder.model if was_device.type == "cpu" else encoder.model.to("cpu")
    try:
        pixels = torch.rand(2, 3, encoder.image_size, encoder.image_size)
        ids = encoder.tokenize(["a photo of a vase", "a mesh"])
        with tempfile.TemporaryDirectory(dir=directory, prefix=".export-") as scratch:
            scratch = Path(scratch)
            _export(_ImageTower(encoder).eval(), pixels, scratch / IMAGE_FILE, "pixels", "image_embeds")
            _export(_TextTower(encoder).eval(), ids, scratch / TEXT_FILE, "input_ids", "text_embeds")
            for name in (IMAGE_FILE, TEXT_FILE):
                os.replace(scratch / name, directory / name)
            for stale in directory.glob("*.int8.onnx"):
                stale.unlink()
            partial = scratch / MANIFEST
            partial.write_text(json.dumps(_manifest(encoder), indent=2))
            os.replace(partial, manifest)
    except EncoderError:
        raise
    except Exception as error:
        reason = (str(error).strip().splitlines() or [type(error).__name__])[0][:200]
        raise EncoderError(f"ONNX export of {encoder.name} into {directory} failed: {reason}") from error
    finally:
        if was_device.type != "cpu":
            model_cpu.to(was_device)
    return directory


def default_cache_dir() -> Path:
    """``$TEXT2MESH_CACHE/onnx`` when that is set, else ``~/.cache/text2mesh/onnx``."""
    root = os.environ.get(CACHE_ENV)
    return (Path(root).expanduser() if root else Path.home() / ".cache" / "text2mesh") / "onnx"


def is_complete_export(directory: Path, identity: str) -> bool:
    try:
        manifest = json.loads((directory / MANIFEST).read_text())
    except (OSError, ValueError):
        return False
    return (manifest.get("identity") == identity and manifest.get("format_version") == FORMAT_VERSION
            and (directory / IMAGE_FILE).is_file() and (directory / TEXT_FILE).is_file())
