"""The demo encoder's model card, written by the training script from its measured numbers."""

from __future__ import annotations

from pathlib import Path

from text2mesh.encoders.demo.vocabulary import COLOURS, OBJECTS, PATTERNS

__all__ = ["write_model_card"]

_TEMPLATE = """# text2mesh demo encoder

A tiny dual image/text encoder with open_clip's CLIP architecture, trained from scratch by this
project on renders of procedurally coloured and displaced meshes. It exists so that the stylize
pipeline runs, and can be tested, on an offline machine without pretrained CLIP weights.
**It is a demo, not CLIP**: it knows only the small vocabulary below and nothing about the world.
Use it with `--encoder demo`.

## Architecture

{vision_line}
- Text: transformer, context length {text[context_length]}, width {text[width]}, {text[layers]} layers,
  {text[heads]} heads, CLIP's BPE tokenizer (`open_clip.tokenize`, vocabulary {text[vocab_size]}).
- Joint embedding dimension {embed_dim}; input normalisation is CLIP's mean/std.
- Weights: `weights.safetensors`, {weights[dtype]}, {megabytes:.1f} MiB, sha256 `{weights[sha256]}`
  (checked on every load; a corrupted or truncated file is refused).

## Vocabulary

- Colours: {colours}.
- Patterns: {patterns}; two-colour phrasings such as "a blue and yellow striped vase" or
  "a red sphere with white spots".
- Geometry: smooth or bumpy (displacements along the normals), also in plain gray renders.
- Objects (optional in prompts): {objects}; "object" and "shape" work as generic nouns.

Words outside this vocabulary have untrained embeddings: prompts using them mean nothing to it.

## Training data

Generated, never downloaded. Each style picks an object, a pattern, one or two colours and smooth
or bumpy geometry; it becomes per-vertex colours (with smooth random Fourier-feature colour noise,
as a neural style field produces) and per-vertex displacements along the normals (random
Fourier-feature bumps, at most 0.1 like the field's `0.1 tanh`). Meshes are rendered by the
project's own torch rasterizer and spherical-harmonic shading in the stylize loop's frame (the
mesh inside the unit sphere about its vertex centroid) with the Text2Mesh camera (field of view
pi/3, distance about 2, random azimuth, Gaussian elevation) over mostly white, sometimes gray or
coloured backgrounds; about 15% are plain gray displacement-only renders. During training the
stylize loop's augmentations are applied to half of the images (random perspective, or for a fifth
of all images 10%-area crops with perspective), plus mild blur, noise and exposure jitter.
Some colours are only faintly tinted, and two in five patterned styles are faint (both colours
washed towards gray, or a blend of the two that varies only a little across the surface), as a
field looks while it forms, so that an optimiser starting from a uniform field is led towards
the colour and pattern named. Captions are drawn in several phrasings per style, with words
sometimes left out.

Recipe: {training[styles]} styles x {training[views]} views; {training[stopped_after]} AdamW steps
of a warmup + cosine schedule over {training[steps]} steps, {training[batch]} pairs per step (half of
them twins of the other half: the same style but for geometry or pattern), peak learning rate
{training[lr]}, seed {training[seed]}, {training[threads]} torch thread(s), {training[precision]} compute
(float32 weights).{pattern_head_note} It took {training[minutes]} minutes on the machine that built
these weights (which was shared with other jobs){cache_note}.

## Held-out zero-shot accuracy

Measured on {accuracy[images]} freshly rendered images (new styles, seeds and views), choosing the
best of a set of prompts. The styles are drawn like the training data, except that the pattern
task's are all at full contrast: a faint, still-forming pattern is part of the training curriculum,
and its label barely shows.

| task | prompts | accuracy |
|---|---|---|
| colour | "a {{colour}} {{object}}", {n_colours} colours | {accuracy[colour]:.1%} |
| pattern | "a plain {{a}} {{object}}" / "a {{a}} and {{b}} {{pattern}} {{object}}" | {accuracy[pattern]:.1%} |
| smooth vs bumpy | "a smooth ..." / "a bumpy ..." | {accuracy[geometry]:.1%} |
| smooth vs bumpy, gray renders only | "a smooth gray {{object}}" / "a bumpy gray {{object}}" | {accuracy[geometry_gray]:.1%} |

{confusion}With the faint patterns of the training data in the pattern task, its accuracy is lower still.

## Retraining

    python -m tools.demo_encoder.train            # writes the files next to this card
    python -m tools.demo_encoder.train --output DIR --seed {training[seed]} --steps {training[steps]} \\
        --stop-after {training[stopped_after]} --pattern-head {training[pattern_head]} \\
        --threads {training[threads]} --precision {training[precision]}

The run prints progress and validation accuracy, caches its renders in `/tmp/text2mesh-demo-cache`
and, with the defaults, finishes in under an hour on two CPU cores.
"""


def _vision_line(vision: dict) -> str:
    """The card's line on the image tower: open_clip builds a ModifiedResNet when ``layers`` is a list."""
    size = f"{vision['image_size']}x{vision['image_size']} input"
    if isinstance(vision["layers"], (list, tuple)):
        stages = ", ".join(str(n) for n in vision["layers"])
        return (f"- Vision: convolutional, open_clip's ModifiedResNet (CLIP's RN50 design: three-convolution\n"
                f"  stem, bottleneck stages, attention pooling), {size}, blocks per stage ({stages}),\n"
                f"  width {vision['width']}, attention-pool head width {vision['head_width']}.")
    return (f"- Vision: ViT, {size}, patch {vision['patch_size']},\n"
            f"  width {vision['width']}, {vision['layers']} layers, head width {vision['head_width']}.")


def _pattern_head_note(training: dict) -> str:
    """The recipe's sentences on the auxiliary pattern loss (empty for runs without it)."""
    weight = training.get("pattern_head", 0)
    if not weight:
        return ""
    fade = training.get("pattern_head_fade", 0)
    fading = f" Its weight falls linearly towards zero over the last {fade:.0%} of the schedule." if fade else ""
    return (f" An auxiliary loss, weighted {weight}, trains a linear head to name the pattern of each\n"
            f"full-contrast coloured render from the image trunk's mean-pooled last-stage features (faint\n"
            f"ones are left unnamed); the head is dropped after training.{fading}")


def _confusion_section(confusion: list[list[int]]) -> str:
    """The pattern task's confusion table and its most common mistake (empty for configs without one)."""
    if not confusion:
        return ""
    header = "| shown \\ chosen | " + " | ".join(PATTERNS) + " |\n|---|" + "---|" * len(PATTERNS) + "\n"
    rows = "".join(f"| {shown} | " + " | ".join(str(n) for n in counts) + " |\n"
                   for shown, counts in zip(PATTERNS, confusion))
    count, shown, chosen = max((confusion[i][j], i, j) for i in range(len(PATTERNS)) for j in range(len(PATTERNS))
                               if i != j)
    return (f"Pattern choices on the held-out set:\n\n{header}{rows}\nThe most common mistake: "
            f"{PATTERNS[shown]} taken for {PATTERNS[chosen]}, {count} times in {sum(confusion[shown])}.\n\n")


def write_model_card(path: Path, config: dict) -> None:
    """Write ``MODEL_CARD.md`` for the model described by ``config`` (the ``config.json`` dict)."""
    model_cfg = config["model_cfg"]
    text = _TEMPLATE.format(
        vision_line=_vision_line(model_cfg["vision_cfg"]), text=model_cfg["text_cfg"],
        embed_dim=model_cfg["embed_dim"],
        weights=config["weights"], megabytes=config["weights"]["bytes"] / 2**20,
        colours=", ".join(COLOURS), patterns=", ".join(PATTERNS), objects=", ".join(OBJECTS),
        training={"pattern_head": 0, **config["training"]},  # configs from before the head lack it
        cache_note="; its renders were read from the cache, so this time leaves out rendering them"
        if config["training"].get("renders_from_cache") else "",
        pattern_head_note=_pattern_head_note(config["training"]),
        confusion=_confusion_section(config.get("held_out_pattern_confusion", [])),
        accuracy=config["held_out_accuracy"], n_colours=len(COLOURS))
    partial = path.with_name(path.name + ".partial")
    partial.write_text(text, encoding="utf-8")
    partial.replace(path)
