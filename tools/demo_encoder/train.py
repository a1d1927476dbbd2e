"""Train the demo encoder from scratch: ``python -m tools.demo_encoder.train``.

Renders a captioned data set with the project's rasterizer (cached on disk), trains a tiny
open_clip CLIP contrastively on it with the stylize loop's augmentations, measures zero-shot
accuracy on held-out renders and writes ``config.json``, ``weights.safetensors`` (float16) and
``MODEL_CARD.md``. Everything is seeded: the same arguments give the same data and, on the same
machine and thread count, the same weights.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F
from torch.nn.attention import SDPBackend, sdpa_kernel

from text2mesh.encoders.demo import CONFIG_FILE, DEMO_DIRECTORY, WEIGHTS_FILE, build_model
from text2mesh.encoders.demo.vocabulary import PATTERNS
from tools.demo_encoder import data as data_module
from tools.demo_encoder import dataset as dataset_module
from tools.demo_encoder.card import write_model_card
from tools.demo_encoder.dataset import RenderSet, augment_batch, make_render_set
from tools.demo_encoder.evaluate import make_zero_shot_set, zero_shot_accuracy

__all__ = ["MODEL_CFG", "PREPROCESS", "main"]

IMAGE_SIZE = 64
MODEL_CFG = {
    "embed_dim": 128,
    # A list of stages makes open_clip build its ModifiedResNet (CLIP's RN50 design): convolutions
    # learn stripes, checks, spots and bump shading in fewer steps than a from-scratch ViT.
    "vision_cfg": {"image_size": IMAGE_SIZE, "layers": [1, 1, 1, 1], "width": 24, "head_width": 32},
    "text_cfg": {"context_length": 32, "vocab_size": 49408, "width": 64, "heads": 4, "layers": 4},
    "quick_gelu": False,
}
"""open_clip ``CLIP`` arguments of the demo encoder (CLIP's BPE vocabulary of 49408 tokens)."""

PREPROCESS = {"image_size": IMAGE_SIZE, "mean": [0.48145466, 0.4578275, 0.40821073],
              "std": [0.26862954, 0.26130258, 0.27577711]}
"""Input size and CLIP's normalisation, so the demo is a drop-in for real CLIP in the pipeline."""

PATTERN_HEAD_FADE = 0.67
"""Fraction of the schedule, at its end, over which the auxiliary pattern loss's weight falls to zero."""

DEFAULT_STOP_AFTER = 5000
"""Steps of the default 8000-step schedule that the shipped weights were trained for."""

VALIDATION_SEED = 7_000_001
HELD_OUT_SEED = 9_000_001


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m tools.demo_encoder.train", description=__doc__.splitlines()[0])
    parser.add_argument("--output", type=Path, default=DEMO_DIRECTORY, help="folder for config, weights, model card")
    parser.add_argument("--cache", type=Path, default=Path("/tmp/text2mesh-demo-cache"), help="render cache folder")
    parser.add_argument("--styles", type=int, default=8000, help="styles in the training set")
    parser.add_argument("--views", type=int, default=4, help="renders per style")
    parser.add_argument("--steps", type=int, default=8000, help="optimisation steps")
    parser.add_argument("--stop-after", type=int, default=DEFAULT_STOP_AFTER,
                        help="stop after this many steps of the --steps schedule; the shipped weights stop at "
                             f"{DEFAULT_STOP_AFTER} of 8000, where two-colour stylizations are balanced (see docs/guide/weights.md)")
    parser.add_argument("--batch", type=int, default=96, help="image-caption pairs per step")
    parser.add_argument("--lr", type=float, default=1e-3, help="peak AdamW learning rate")
    parser.add_argument("--pattern-head", type=float, default=0.5, metavar="WEIGHT",
                        help="weight of an auxiliary loss in which a linear head (dropped after training) names the "
                             "pattern of each full-contrast coloured render from the image trunk's pooled features "
                             "(0: none); it lifts pattern accuracy from about 70%% to about 88%%")
    parser.add_argument("--seed", type=int, default=0, help="seed of data, initialisation and batches")
    # one thread: on a busy 2-core machine a second OpenMP thread makes the small ops slower
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--precision", choices=["bfloat16", "float32"], default="bfloat16",
                        help="compute precision of the training steps: bfloat16 autocast is ~1.7x faster on CPUs "
                             "with AVX-512 BF16 or AMX (weights and optimiser state stay float32)")
    parser.add_argument("--eval-every", type=int, default=500, help="steps between validation accuracies")
    parser.add_argument("--validation", type=int, default=40, help="validation images per zero-shot task")
    parser.add_argument("--held-out", type=int, default=200, help="held-out images per zero-shot task")
    return parser


def _render_set(args, log) -> tuple[RenderSet, bool]:
    """The training renders, and whether they were read from the cache."""
    # the cache is only valid for the code that rendered it
    sources = b"".join(Path(module.__file__).read_bytes() for module in (data_module, dataset_module))
    version = hashlib.sha256(sources).hexdigest()[:10]
    key = f"styles{args.styles}-views{args.views}-size{IMAGE_SIZE}-seed{args.seed}-{version}"
    path = args.cache / f"renders-{key}.npz"
    if path.exists():
        log(f"using cached renders {path}")
        return RenderSet.load(path), True
    log(f"rendering {args.styles * args.views} training images ({key})")
    data = make_render_set(args.styles, args.views, IMAGE_SIZE, seed=args.seed, log=log)
    args.cache.mkdir(parents=True, exist_ok=True)
    partial = path.with_suffix(".partial.npz")
    data.save(partial)
    partial.replace(path)
    return data, False


def _tokenized_captions(data: RenderSet, context_length: int) -> torch.Tensor:
    import open_clip

    flat = [c for options in data.captions for c in options]
    tokens = open_clip.tokenize(flat, context_length=context_length)
    return tokens.view(len(data.captions), -1, context_length)


def _parameter_groups(model, weight_decay: float):
    decay, no_decay = [], []
    for name, parameter in model.named_parameters():
        small = parameter.ndim < 2 or "embedding" in name or "logit_scale" in name or name.endswith("class_embedding")
        (no_decay if small else decay).append(parameter)
    return [{"params": decay, "weight_decay": weight_decay}, {"params": no_decay, "weight_decay": 0.0}]


def _contrastive_loss(image_features, text_features, logit_scale, same):
    """Symmetric InfoNCE where every pair marked in ``same`` [B, B] counts as a positive."""
    logits = logit_scale.exp().clamp(max=100) * image_features @ text_features.T
    targets = same.float() / same.float().sum(1, keepdim=True)
    return (F.cross_entropy(logits, targets) + F.cross_entropy(logits.T, targets.T)) / 2


def _pattern_labels(data: RenderSet) -> torch.Tensor:
    """``[M]`` int64: each style's pattern index in :data:`.data.PATTERNS`, -1 where none is to be named.

    Uncoloured, multicoloured and faint styles get -1. Naming the pattern of a faint render would
    teach the image features to ignore contrast, and the stylize loop relies on a faint pattern
    scoring below a vivid one (with faint renders labelled, blue and yellow stripes came out in a
    dull slate blue).
    """
    return torch.tensor([PATTERNS.index(s.pattern) if s.colours and not faint else -1
                         for s, faint in zip(data.styles, data.faint)], dtype=torch.int64)


def _pattern_head_loss(head: torch.nn.Linear, features: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of the auxiliary pattern head, which makes the image tower tell patterns apart.

    Trained by captions alone, the image features barely separate checks from spots (a linear
    probe on them does no better than zero-shot); naming the pattern of every render gives the
    image tower that signal directly.

    Args:
        head: linear map from the features to one logit per pattern.
        features: ``[B, C]`` float32 unit features of the renders (see :class:`_TrunkFeatures`).
        labels: ``[B]`` int64 pattern indices, -1 where a render has no pattern to name.

    Returns:
        The mean loss over the labelled renders (zero when there are none), a float32 scalar.
    """
    if not (labels >= 0).any():
        return features.new_zeros(())
    # unit features bound the logits by the head's norm; the factor lets it grow confident quickly
    return F.cross_entropy(10 * head(features), labels, ignore_index=-1)


class _TrunkFeatures:
    """The pattern head's input: the image trunk's last feature map, mean-pooled and unit-normalised.

    The head reads the trunk rather than the joint embedding after the attention pool: trained on
    the embedding, it made the embedding favour pattern over colour balance, and blue and yellow
    stripe stylizations came out mostly one colour (see docs/guide/weights.md). A forward hook on the last
    stage keeps its output of the latest forward pass.

    Args:
        model: an open_clip CLIP whose image tower is a ModifiedResNet.
    """

    def __init__(self, model):
        stage = model.visual.layer4
        self.channels = stage[-1].conv3.out_channels
        self._output: torch.Tensor | None = None
        self._hook = stage.register_forward_hook(self._keep)

    def _keep(self, module, inputs, output) -> None:
        self._output = output

    def pooled(self) -> torch.Tensor:
        """``[B, channels]`` float32 unit features of the latest forward pass's images."""
        return F.normalize(self._output.float().mean((2, 3)), dim=-1)

    def remove(self) -> None:
        """Detach the hook, leaving the model as it was built."""
        self._hook.remove()
        self._output = None


def _pattern_head_weight(weight: float, step: int, total: int) -> float:
    """The auxiliary pattern loss's weight at ``step`` of a ``total``-step schedule.

    ``weight`` until the last :data:`PATTERN_HEAD_FADE` of the schedule, then falling linearly
    towards zero. Kept at full weight to the end, the head goes on sharpening the image features'
    patterns at the expense of their colours: with the head on the joint embedding, blue and
    yellow stripe stylizations blended into olive and the smaller colour covered 0.06-0.21 of the
    sphere over four seeds, against 0.19-0.24 with this fade.
    """
    return weight * min(1.0, (total - step) / (PATTERN_HEAD_FADE * total))


def _encode(model, images: torch.Tensor, tokens: torch.Tensor, precision: str) -> tuple[torch.Tensor, torch.Tensor]:
    """Unit image and text features, float32, computed in ``precision`` ("bfloat16" or "float32").

    Args:
        model: the open_clip CLIP being trained (its parameters stay float32).
        images: ``[B, 3, S, S]`` float32, normalised.
        tokens: ``[T, context_length]`` int64.

    Returns:
        ``([B, D], [T, D])`` float32.
    """
    # channels-last is oneDNN's fast layout for convolutions; the math attention kernel because the
    # CPU's fused one has a slow bfloat16 backward
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bfloat16"), sdpa_kernel(SDPBackend.MATH):
        image_features = model.encode_image(images.contiguous(memory_format=torch.channels_last))
        text_features = model.encode_text(tokens)
    return F.normalize(image_features.float(), dim=-1), F.normalize(text_features.float(), dim=-1)


def _learning_rate(step: int, total: int, peak: float, warmup: int = 150) -> float:
    if step < warmup:
        return peak * (step + 1) / warmup
    progress = (step - warmup) / max(1, total - warmup)
    return peak * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * progress)))


def _write_outputs(model, output: Path, args, accuracy, elapsed: float, renders_from_cache: bool, log) -> None:
    from safetensors.torch import save as save_safetensors

    output.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().to(torch.float16).contiguous().cpu() for k, v in model.state_dict().items()}
    # one metadata entry: several are written in no fixed order, and the checksum must repeat
    blob = save_safetensors(state, metadata={"format": "pt"})
    config = {
        "name": "text2mesh-demo",
        "description": "Tiny CLIP-architecture demo encoder trained on procedural renders; not CLIP.",
        "model_cfg": MODEL_CFG,
        "preprocess": PREPROCESS,
        "tokenizer": "CLIP BPE (open_clip.tokenize)",
        "weights": {"file": WEIGHTS_FILE, "dtype": "float16", "bytes": len(blob),
                    "sha256": hashlib.sha256(blob).hexdigest()},
        "training": {"seed": args.seed, "styles": args.styles, "views": args.views, "steps": args.steps,
                     "stopped_after": _stop_after(args), "batch": args.batch, "lr": args.lr,
                     "threads": args.threads, "precision": args.precision, "pattern_head": args.pattern_head,
                     "pattern_head_fade": PATTERN_HEAD_FADE,
                     "minutes": round(elapsed / 60, 1), "renders_from_cache": renders_from_cache},
        "held_out_accuracy": accuracy.as_dict(),
        "held_out_pattern_confusion": accuracy.pattern_confusion,
    }
    for name, payload in ((WEIGHTS_FILE, blob), (CONFIG_FILE, json.dumps(config, indent=2).encode() + b"\n")):
        partial = output / (name + ".partial")
        partial.write_bytes(payload)
        partial.replace(output / name)
    write_model_card(output / "MODEL_CARD.md", config)
    log(f"wrote {output / WEIGHTS_FILE} ({len(blob) / 2**20:.1f} MiB), {CONFIG_FILE}, MODEL_CARD.md")


def _stop_after(args) -> int:
    return min(args.stop_after, args.steps)


def finish(model, args, start_time: float, renders_from_cache: bool, log=print) -> None:
    """Measure held-out accuracy of the float16-rounded ``model`` and write the output files."""
    model.eval()
    context_length = MODEL_CFG["text_cfg"]["context_length"]
    info = {**PREPROCESS, "context_length": context_length}
    log(f"rendering held-out set ({3 * args.held_out} images, seed {HELD_OUT_SEED})")
    held_out = make_zero_shot_set(args.held_out, IMAGE_SIZE, HELD_OUT_SEED)
    # measure the model as shipped: float16 weights read back as float32
    model.load_state_dict({k: v.half().float() for k, v in model.state_dict().items()})
    accuracy = zero_shot_accuracy(model, info, held_out)
    log("held-out zero-shot accuracy: " + ", ".join(f"{k} {v:.3f}" for k, v in accuracy.as_dict().items()))
    elapsed = time.time() - start_time
    _write_outputs(model, args.output, args, accuracy, elapsed, renders_from_cache, log)
    log(f"done in {elapsed / 60:.1f} min")


def train(args, log=print):
    """Run the whole recipe with parsed ``args``; returns the trained model (float32, eval mode)."""
    torch.set_num_threads(args.threads)
    start_time = time.time()
    data, renders_from_cache = _render_set(args, log)
    context_length = MODEL_CFG["text_cfg"]["context_length"]
    tokens = _tokenized_captions(data, context_length)
    validation = make_zero_shot_set(args.validation, IMAGE_SIZE, VALIDATION_SEED)
    info = {**PREPROCESS, "context_length": context_length}

    torch.manual_seed(args.seed)
    model = build_model(MODEL_CFG).to(memory_format=torch.channels_last)  # see _encode
    # fused: one pass over all parameters, 4x faster on the CPU than the per-tensor loop
    groups = _parameter_groups(model, 0.1)
    if args.pattern_head > 0:
        trunk = _TrunkFeatures(model)
        pattern_head = torch.nn.Linear(trunk.channels, len(PATTERNS), bias=False)
        groups.append({"params": list(pattern_head.parameters()), "weight_decay": 0.0})
        pattern_labels = _pattern_labels(data)
    optimizer = torch.optim.AdamW(groups, lr=args.lr, betas=(0.9, 0.98), eps=1e-6, fused=True)
    mean = torch.tensor(PREPROCESS["mean"]).view(1, 3, 1, 1)
    std = torch.tensor(PREPROCESS["std"]).view(1, 3, 1, 1)
    generator = torch.Generator().manual_seed(args.seed)
    images_all = torch.from_numpy(data.images)
    masks_all = torch.from_numpy(data.masks)
    pairs = len(data.styles) // 2
    log(f"training {sum(p.numel() for p in model.parameters()) / 1e6:.2f}M parameters on {len(images_all)} "
        f"renders for {args.steps} steps of {args.batch}")
    tick = time.time()
    for step in range(_stop_after(args)):
        # half a batch of random twin pairs: each style next to one differing in geometry or pattern
        pair = torch.randint(pairs, (args.batch // 2,), generator=generator)
        styles = torch.stack([2 * pair, 2 * pair + 1], 1).reshape(-1)
        batch = styles * args.views + torch.randint(args.views, (len(styles),), generator=generator)
        images = images_all[batch].permute(0, 3, 1, 2).float() / 255
        images = augment_batch(images, masks_all[batch], generator)
        choice = torch.randint(tokens.shape[1], (len(batch),), generator=generator)
        text = tokens[styles, choice]
        same = (styles[:, None] == styles[None]) | (text[:, None] == text[None]).all(-1)
        for group in optimizer.param_groups:
            group["lr"] = _learning_rate(step, args.steps, args.lr)
        model.train()
        image_features, text_features = _encode(model, (images - mean) / std, text, args.precision)
        loss = _contrastive_loss(image_features, text_features, model.logit_scale, same)
        if args.pattern_head > 0:
            weight = _pattern_head_weight(args.pattern_head, step, args.steps)
            loss = loss + weight * _pattern_head_loss(pattern_head, trunk.pooled(), pattern_labels[styles])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
        if step % 50 == 0 or step == _stop_after(args) - 1:
            rate = 50 * args.batch / max(1e-9, time.time() - tick) if step else 0.0
            tick = time.time()
            log(f"step {step:5d}/{args.steps}  loss {loss.item():.3f}  lr {optimizer.param_groups[0]['lr']:.2e}  "
                f"scale {model.logit_scale.exp().item():.1f}  {rate:.0f} img/s  {(time.time() - start_time) / 60:.1f} min")
        if (step + 1) % args.eval_every == 0 and step + 1 < _stop_after(args):
            model.eval()
            accuracy = zero_shot_accuracy(model, info, validation)
            log(f"validation at step {step + 1}: " + ", ".join(f"{k} {v:.3f}" for k, v in accuracy.as_dict().items()))
            args.cache.mkdir(parents=True, exist_ok=True)
            torch.save(model.state_dict(), args.cache / "checkpoint.pt")  # to inspect a run in progress
    if args.pattern_head > 0:
        trunk.remove()
    finish(model, args, start_time, renders_from_cache, log)
    return model


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if not (math.isfinite(args.pattern_head) and args.pattern_head >= 0):
        print("error: --pattern-head must be zero (no auxiliary head) or a positive weight", file=sys.stderr)
        return 1
    for name in ("styles", "views", "steps", "stop_after", "batch", "threads", "eval_every", "validation", "held_out"):
        if getattr(args, name) < 1:
            print(f"error: --{name.replace('_', '-')} must be a positive integer", file=sys.stderr)
            return 1

    def log(line: str) -> None:
        print(line, flush=True)

    train(args, log)
    return 0


if __name__ == "__main__":
    sys.exit(main())
