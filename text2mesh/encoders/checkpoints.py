"""Reading CLIP checkpoint files into state dicts, whatever format they come in.

Supported: open_clip state dicts and training checkpoints (``torch.save``; ``{"state_dict": ...}``
with or without DistributedDataParallel's ``module.`` prefix), OpenAI's original checkpoints (the
TorchScript archive that OpenAI publishes, and plain state dicts saved from it), and safetensors.
OpenAI's models use QuickGELU, which the weights alone do not reveal; the format tells it for the
TorchScript archive and the caller's ``pretrained`` tag tells it otherwise.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import torch
from safetensors.torch import load_file

from text2mesh.errors import EncoderError

__all__ = ["Checkpoint", "read_checkpoint", "load_into"]

# Entries that OpenAI's TorchScript archives carry beside the weights.
_OPENAI_EXTRA_KEYS = ("input_resolution", "context_length", "vocab_size")
# open_clip's file names in a Hugging Face hub repository folder, preferred first.
_HUB_FOLDER_FILES = ("open_clip_model.safetensors", "open_clip_pytorch_model.safetensors",
                     "open_clip_pytorch_model.bin", "open_clip_pytorch_model.pth")


@dataclass
class Checkpoint:
    """Weights read from a file.

    Attributes:
        state_dict: parameter name -> tensor, in open_clip's naming.
        format: "openai-torchscript", "openai-state-dict", "state-dict" or "safetensors".
        path: the file read.
    """

    state_dict: dict[str, torch.Tensor]
    format: str
    path: Path

    @property
    def is_openai(self) -> bool:
        """True when the file is in one of OpenAI's own formats (those models use QuickGELU)."""
        return self.format.startswith("openai")



_FORMATS = ("an open_clip state dict or an OpenAI checkpoint (torch.save or TorchScript, .pt/.bin), a .safetensors "
            "file, or a Hugging Face open_clip folder")

def _is_torchscript_archive(path: Path) -> bool:
    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as archive:
        return any(name == "constants.pkl" or name.endswith("/constants.pkl") for name in archive.namelist())


def _unwrap(checkpoint, path: Path) -> dict[str, torch.Tensor]:
    if isinstance(checkpoint, dict) and isinstance(checkpoint.get("state_dict"), dict):
        checkpoint = checkpoint["state_dict"]
    if not isinstance(checkpoint, dict) or not checkpoint:
        raise EncoderError(f"{path} holds no state dict (found {type(checkpoint).__name__}); "
                           f"give an open_clip, OpenAI or safetensors CLIP checkpoint")
    if all(isinstance(key, str) and key.startswith("module.") for key in checkpoint):
        checkpoint = {key[len("module."):]: value for key, value in checkpoint.items()}
    tensors = {key: value for key, value in checkpoint.items() if isinstance(value, torch.Tensor)}
    if not tensors:
        raise EncoderError(f"{path} holds no tensors; give an open_clip, OpenAI or safetensors CLIP checkpoint")
    return tensors


def read_checkpoint(path: str | Path) -> Checkpoint:
    """Read a checkpoint file into a :class:`Checkpoint` on the CPU.

    Args:
        path: a ``.safetensors`` file, a ``torch.save`` file (state dict or training checkpoint),
            an OpenAI TorchScript archive, or a folder downloaded from an open_clip repository of
            the Hugging Face hub (holding ``open_clip_model.safetensors`` or
            ``open_clip_pytorch_model.bin``).

    Raises:
        EncoderError: the file is missing or is not a checkpoint of a supported format.
    """
    path = Path(path).expanduser()
    if path.is_dir():
        found = next((path / name for name in _HUB_FOLDER_FILES if (path / name).is_file()), None)
        if found is None:
            raise EncoderError(f"folder {path} holds none of {', '.join(_HUB_FOLDER_FILES)}; give the checkpoint "
                               f"file itself or an open_clip repository folder from the Hugging Face hub")
        path = found
    if not path.is_file():
        raise EncoderError(f"CLIP weights file {path} does not exist; check the --clip-weights path")
    try:
        if path.suffix == ".safetensors":
            return Checkpoint(_unwrap(load_file(str(path), device="cpu"), path), "safetensors", path)
        if _is_torchscript_archive(path):
            module = torch.jit.load(str(path), map_location="cpu")
            state = {key: value for key, value in module.state_dict().items() if key not in _OPENAI_EXTRA_KEYS}
            return Checkpoint(_unwrap(state, path), "openai-torchscript", path)
        state = torch.load(str(path), map_location="cpu", weights_only=True)
    except EncoderError:
        raise
    except Exception as error:  # corrupt file, wrong format, unpickling refused
        text = str(error).strip()
        # torch's long advice about weights_only is not ours to give
        if "Unsupported global" in text:
            reason = "it holds Python objects besides tensors, which are not loaded because they could run code"
        else:
            reason = "it is not a checkpoint file"
        raise EncoderError(f"cannot read CLIP weights {path}: {reason}; expected {_FORMATS}") from None
    state = _unwrap(state, path)
    if any(key in state for key in _OPENAI_EXTRA_KEYS):
        state = {key: value for key, value in state.items() if key not in _OPENAI_EXTRA_KEYS}
        return Checkpoint(state, "openai-state-dict", path)
    return Checkpoint(state, "state-dict", path)


def load_into(model: torch.nn.Module, checkpoint: Checkpoint, model_name: str) -> None:
    """Copy the checkpoint's weights into an open_clip model, strictly.

    Raises:
        EncoderError: the weights do not fit the model's architecture.
    """
    # deferred: open_clip takes about 5 s to import; only loading a CLIP model needs it
    from open_clip.model import convert_to_custom_text_state_dict, resize_pos_embed, resize_text_pos_embed

    state = dict(checkpoint.state_dict)
    # Older open_clip and OpenAI checkpoints name the text tower flat; CustomTextCLIP nests it.
    if "positional_embedding" in state and not hasattr(model, "positional_embedding"):
        state = convert_to_custom_text_state_dict(state)
    for key in ("logit_scale", "logit_bias"):
        target = getattr(model, key, None)
        if key in state and isinstance(target, torch.Tensor) and state[key].ndim != target.ndim:
            state[key] = state[key].reshape(target.shape)
    if "logit_bias" not in state and getattr(model, "logit_bias", None) is not None and "logit_scale" in state:
        state["logit_bias"] = torch.zeros_like(state["logit_scale"])
    try:
        resize_pos_embed(state, model)
        resize_text_pos_embed(state, model)
        result = model.load_state_dict(state, strict=False)
    except (RuntimeError, KeyError, ValueError, AssertionError) as error:  # open_clip asserts on widths
        first = str(error).strip().splitlines()[-1].strip() if str(error).strip() else type(error).__name__
        raise EncoderError(f"weights {checkpoint.path} do not fit CLIP model {model_name}: {first[:200]}; "
                           f"pass the model name the file was trained as") from None
    if result.missing_keys or result.unexpected_keys:
        if any(key.startswith(("vision_model.", "text_model.")) for key in result.unexpected_keys):
            raise EncoderError(f"weights {checkpoint.path} are a Hugging Face transformers CLIPModel, not an "
                               f"open_clip checkpoint; use the repository's open_clip_* file instead")
        parts = []
        if result.missing_keys:
            parts.append(f"{len(result.missing_keys)} missing (e.g. {result.missing_keys[0]})")
        if result.unexpected_keys:
            parts.append(f"{len(result.unexpected_keys)} unexpected (e.g. {result.unexpected_keys[0]})")
        raise EncoderError(f"weights {checkpoint.path} do not fit CLIP model {model_name}: "
                           f"{', '.join(parts)} parameters; pass the model name the file was trained as")
