"""Helpers of the encoder tests: the oracle's preprocessing and checkpoint writers in every format."""

from __future__ import annotations

import torch

OPENAI_MEAN = (0.48145466, 0.4578275, 0.40821073)
OPENAI_STD = (0.26862954, 0.26130258, 0.27577711)
CHECKPOINT_FORMATS = ("open_clip", "training", "safetensors", "openai_torchscript", "openai_state_dict")


def normalized(images: torch.Tensor, mean=OPENAI_MEAN, std=OPENAI_STD) -> torch.Tensor:
    """The oracle's preprocessing for images already at the model's input size."""
    return (images - torch.tensor(mean).view(1, 3, 1, 1)) / torch.tensor(std).view(1, 3, 1, 1)


class _OpenAIStyle(torch.nn.Module):
    """The module layout of OpenAI's TorchScript archives: CLIP's weights plus three constants."""

    def __init__(self, model: torch.nn.Module, image_size: int, context_length: int, vocab_size: int):
        super().__init__()
        for name, child in model.named_children():
            setattr(self, name, child)
        for name, parameter in model.named_parameters(recurse=False):
            self.register_parameter(name, parameter)
        for name, value in (("input_resolution", image_size), ("context_length", context_length),
                            ("vocab_size", vocab_size)):
            self.register_buffer(name, torch.tensor(value))

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.visual(image)


def save_checkpoint(model: torch.nn.Module, path, fmt: str, image_size: int) -> None:
    """Write ``model``'s weights to ``path`` in one of CHECKPOINT_FORMATS, as the tools that make them do."""
    state = {key: value.detach().clone() for key, value in model.state_dict().items()}
    extra = {"input_resolution": torch.tensor(image_size), "context_length": torch.tensor(model.context_length),
             "vocab_size": torch.tensor(model.vocab_size)}
    if fmt == "open_clip":
        torch.save(state, path)
    elif fmt == "training":  # open_clip's training script: DistributedDataParallel names under "state_dict"
        torch.save({"epoch": 3, "name": "run", "state_dict": {f"module.{k}": v for k, v in state.items()}}, path)
    elif fmt == "safetensors":
        from safetensors.torch import save_file

        save_file({key: value.contiguous() for key, value in state.items()}, str(path))
    elif fmt == "openai_state_dict":  # OpenAI's layout and half precision, as a plain state dict
        torch.save({**{key: value.half() for key, value in state.items()}, **extra}, path)
    elif fmt == "openai_torchscript":
        wrapper = _OpenAIStyle(model, image_size, model.context_length, model.vocab_size).eval()
        example = torch.rand(1, 3, image_size, image_size)
        with torch.no_grad():
            torch.jit.trace(wrapper, example, check_trace=False).save(str(path))
    else:
        raise ValueError(fmt)


def checkpoint_suffix(fmt: str) -> str:
    return ".safetensors" if fmt == "safetensors" else ".pt"
