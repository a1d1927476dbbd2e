"""The built-in demo encoder: a tiny CLIP-architecture model trained by this project on its renders.

It knows a small vocabulary (colours, plain/striped/checkered/spotted patterns, smooth/bumpy
geometry, a few object words) and exists to make the stylize pipeline runnable and testable
offline. It is a demo, not CLIP. ``MODEL_CARD.md`` next to this file describes it; the training
tooling of a source checkout rebuilds it (``python -m tools.demo_encoder.train``).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_safetensors

from text2mesh.errors import EncoderError

__all__ = ["load_demo_model", "DEMO_DIRECTORY", "CONFIG_FILE", "WEIGHTS_FILE"]

DEMO_DIRECTORY = Path(__file__).resolve().parent
"""Where the shipped config, weights and model card live."""

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "weights.safetensors"

_RETRAIN = "reinstall text2mesh or rebuild the files with `python -m tools.demo_encoder.train` in a source checkout"


def _read_config(directory: Path) -> dict:
    path = directory / CONFIG_FILE
    try:
        config = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise EncoderError(f"demo encoder config {path} is missing; {_RETRAIN}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise EncoderError(f"demo encoder config {path} is unreadable ({error}); {_RETRAIN}") from None
    required = {"model_cfg", "preprocess", "weights"}
    if not isinstance(config, dict) or not required <= set(config):
        raise EncoderError(f"demo encoder config {path} lacks {sorted(required)}; {_RETRAIN}")
    return config


def _verified_weights(directory: Path, expected: dict) -> dict[str, torch.Tensor]:
    path = directory / expected.get("file", WEIGHTS_FILE)
    try:
        blob = path.read_bytes()
    except FileNotFoundError:
        raise EncoderError(f"demo encoder weights {path} are missing; {_RETRAIN}") from None
    except OSError as error:
        raise EncoderError(f"demo encoder weights {path} are unreadable ({error}); {_RETRAIN}") from None
    if len(blob) != expected.get("bytes"):
        raise EncoderError(
            f"demo encoder weights {path} are truncated or corrupted ({len(blob)} bytes, "
            f"expected {expected.get('bytes')}); {_RETRAIN}")
    digest = hashlib.sha256(blob).hexdigest()
    if digest != expected.get("sha256"):
        raise EncoderError(
            f"demo encoder weights {path} are corrupted (sha256 {digest[:12]}..., expected "
            f"{str(expected.get('sha256'))[:12]}...); {_RETRAIN}")
    try:
        return load_safetensors(blob)
    except (SafetensorError, ValueError) as error:  # checksum matched a file written wrongly
        raise EncoderError(f"demo encoder weights {path} cannot be parsed ({error}); {_RETRAIN}") from None


def build_model(model_cfg: dict):
    """An untrained ``open_clip.model.CLIP`` from the ``model_cfg`` entry of ``config.json``.

    Args:
        model_cfg: ``{"embed_dim": int, "vision_cfg": {...}, "text_cfg": {...}, "quick_gelu": bool}``
            with open_clip's ``CLIPVisionCfg`` / ``CLIPTextCfg`` field names.

    Returns:
        The model (float32, training mode, random weights).
    """
    # deferred: open_clip takes about 5 s to import; only loading a CLIP model needs it
    from open_clip.model import CLIP, CLIPTextCfg, CLIPVisionCfg

    try:
        return CLIP(
            embed_dim=int(model_cfg["embed_dim"]),
            vision_cfg=CLIPVisionCfg(**model_cfg["vision_cfg"]),
            text_cfg=CLIPTextCfg(**model_cfg["text_cfg"]),
            quick_gelu=bool(model_cfg.get("quick_gelu", False)),
        )
    except (KeyError, TypeError, ValueError) as error:
        raise EncoderError(f"demo encoder config has an invalid model_cfg ({error}); {_RETRAIN}") from None


def load_demo_model(device: str | torch.device = "cpu", *, directory: str | Path | None = None):
    """Load the demo encoder, verifying its weights against the checksum in its config.

    Args:
        device: torch device for the model (``"cpu"``, ``"cuda"``, ...).
        directory: folder holding ``config.json`` and ``weights.safetensors`` (default: the files
            shipped in this package).

    Returns:
        ``(model, info)``: an ``open_clip.model.CLIP`` in eval mode, float32, parameters frozen,
        on ``device``; ``info`` is a dict with ``image_size`` (int, square input side),
        ``mean`` and ``std`` (3-tuples of float, the input normalisation), ``context_length``
        (int, tokens per prompt for ``open_clip.tokenize``), ``name`` ("demo") and ``sha256``
        (hex digest of the weights file).

    Raises:
        EncoderError: when a file is missing, unreadable, truncated or fails the checksum, or the
            device is invalid.
    """
    try:
        device = torch.device(device)
    except (RuntimeError, TypeError) as error:
        raise EncoderError(f"invalid device {device!r} for the demo encoder ({error}); use 'cpu' or 'cuda'") from None
    directory = DEMO_DIRECTORY if directory is None else Path(directory)
    config = _read_config(directory)
    state = _verified_weights(directory, config["weights"])
    model = build_model(config["model_cfg"])
    try:
        model.load_state_dict({k: v.float() for k, v in state.items()}, strict=True)
    except RuntimeError as error:
        first_line = str(error).splitlines()[0]
        raise EncoderError(f"demo encoder weights do not fit its config ({first_line}); {_RETRAIN}") from None
    try:
        model = model.to(device)
    except (RuntimeError, AssertionError) as error:
        raise EncoderError(f"cannot move the demo encoder to {device} ({error})") from None
    model.eval().requires_grad_(False)
    preprocess = config["preprocess"]
    info = {
        "name": "demo",
        "image_size": int(preprocess["image_size"]),
        "mean": tuple(float(x) for x in preprocess["mean"]),
        "std": tuple(float(x) for x in preprocess["std"]),
        "context_length": int(config["model_cfg"]["text_cfg"]["context_length"]),
        "sha256": config["weights"]["sha256"],
    }
    return model, info
