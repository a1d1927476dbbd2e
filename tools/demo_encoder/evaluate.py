"""Zero-shot accuracy of the demo encoder on freshly rendered, held-out styles and views.

Three tasks, each a choice among prompts by cosine similarity:

* colour: a plain mesh of one colour, prompts ``"a {colour} {object}"`` over all colours;
* pattern: prompts ``"a plain {a} {object}"`` and ``"a {a} and {b} {pattern} {object}"`` for the
  three two-colour patterns (a plain mesh gets a random second colour ``b`` in its prompts);
* geometry: smooth or bumpy meshes, coloured or plain gray (displacement-only renders), prompts
  ``"a smooth {colours} {object}"`` vs ``"a bumpy {colours} {object}"``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from text2mesh.encoders.demo.vocabulary import COLOURS, OBJECTS, PATTERNS
from tools.demo_encoder.data import Style
from tools.demo_encoder.dataset import render_styles

__all__ = ["Accuracy", "ZeroShotSet", "make_zero_shot_set", "zero_shot_accuracy"]


@dataclass
class Accuracy:
    """Fractions of correct zero-shot choices (``geometry_gray`` is the gray-render part of ``geometry``).

    ``pattern_confusion[i][j]`` counts the pattern-task images showing ``PATTERNS[i]`` for which
    ``PATTERNS[j]`` was chosen (4 x 4 ints; its trace over its sum is ``pattern``).
    """

    colour: float
    pattern: float
    geometry: float
    geometry_gray: float
    images: int
    pattern_confusion: list[list[int]] = field(default_factory=list)

    def as_dict(self) -> dict[str, float]:
        return {"colour": self.colour, "pattern": self.pattern, "geometry": self.geometry,
                "geometry_gray": self.geometry_gray, "images": self.images}


@dataclass
class ZeroShotSet:
    """Renders with, per image, its candidate prompts and the index of the right one.

    Attributes:
        images: ``[N, S, S, 3]`` uint8.
        task: ``N`` task names ("colour", "pattern", "geometry", "geometry_gray").
        prompts: ``N`` lists of candidate prompts.
        answer: ``[N]`` int64 index of the right prompt.
    """

    images: np.ndarray
    task: list[str]
    prompts: list[list[str]]
    answer: np.ndarray


def _colour_phrase(style: Style) -> str:
    if style.uncoloured:
        return "gray"
    if style.pattern == "plain":
        return style.colours[0]
    return f"{style.colours[0]} and {style.colours[1]} {style.pattern}"


def make_zero_shot_set(per_task: int, image_size: int, seed: int, *, faint_patterns: bool = False) -> ZeroShotSet:
    """Render ``per_task`` images for each task from styles, views and seeds drawn from ``seed``.

    Args:
        per_task: images per task (colour, pattern, geometry; a third of geometry is gray renders).
        image_size: square side in pixels.
        seed: seed of styles and views; use one the training data did not (training uses 0..999).
        faint_patterns: draw the pattern task's styles like the training data, faint (still forming)
            patterns included. By default they are at full contrast: a faint pattern is part of the
            training curriculum, and its label barely shows.

    Returns:
        A :class:`ZeroShotSet` of ``3 * per_task`` images.
    """
    rng = np.random.default_rng(seed)
    names = list(COLOURS)
    styles, tasks, prompts, answers = [], [], [], []

    def pick(options):
        return options[rng.integers(len(options))]

    for i in range(per_task):
        colour = names[i % len(names)]
        obj, bumpy = pick(OBJECTS), bool(rng.random() < 0.5)
        styles.append(Style(obj, "plain", (colour,), bumpy, int(rng.integers(2**31))))
        tasks.append("colour")
        prompts.append([f"a {c} {obj}" for c in names])
        answers.append(names.index(colour))
    for i in range(per_task):
        pattern = PATTERNS[i % len(PATTERNS)]
        a, b = (names[k] for k in rng.choice(len(names), 2, replace=False))
        obj, bumpy = pick(OBJECTS), bool(rng.random() < 0.5)
        styles.append(Style(obj, pattern, (a,) if pattern == "plain" else (a, b), bumpy, int(rng.integers(2**31)),
                            may_be_faint=faint_patterns))
        tasks.append("pattern")
        prompts.append([f"a plain {a} {obj}"] + [f"a {a} and {b} {p} {obj}" for p in PATTERNS[1:]])
        answers.append(PATTERNS.index(pattern))
    for i in range(per_task):
        bumpy = i % 2 == 1
        obj = pick(OBJECTS)
        if i % 6 < 2:
            style = Style(obj, "plain", (), bumpy, int(rng.integers(2**31)))
        else:
            pattern = pick(PATTERNS)
            a, b = (names[k] for k in rng.choice(len(names), 2, replace=False))
            style = Style(obj, pattern, (a,) if pattern == "plain" else (a, b), bumpy, int(rng.integers(2**31)))
        styles.append(style)
        tasks.append("geometry_gray" if style.uncoloured else "geometry")
        phrase = _colour_phrase(style)
        prompts.append([f"a smooth {phrase} {obj}", f"a bumpy {phrase} {obj}"])
        answers.append(int(bumpy))
    images, _, _ = render_styles(styles, 1, image_size, rng)
    return ZeroShotSet(images, tasks, prompts, np.asarray(answers, dtype=np.int64))


@torch.no_grad()
def zero_shot_accuracy(model, info: dict, data: ZeroShotSet, batch_size: int = 128) -> Accuracy:
    """Score ``data`` with ``model`` (an open_clip CLIP) and return the accuracy per task.

    Args:
        model: the encoder, in eval mode.
        info: ``image_size``, ``mean``, ``std``, ``context_length`` as from ``load_demo_model``.
        data: the renders and prompts.
        batch_size: images per forward pass.

    Returns:
        :class:`Accuracy`.
    """
    import open_clip

    device = next(model.parameters()).device
    mean = torch.tensor(info["mean"], device=device).view(1, 3, 1, 1)
    std = torch.tensor(info["std"], device=device).view(1, 3, 1, 1)
    features = []
    for start in range(0, len(data.images), batch_size):
        batch = torch.from_numpy(data.images[start:start + batch_size]).to(device).permute(0, 3, 1, 2).float() / 255
        features.append(model.encode_image((batch - mean) / std, normalize=True))
    image_features = torch.cat(features)
    unique = sorted({p for options in data.prompts for p in options})
    tokens = open_clip.tokenize(unique, context_length=info["context_length"]).to(device)
    text_features = torch.cat([model.encode_text(tokens[s:s + 256], normalize=True) for s in range(0, len(unique), 256)])
    row = {p: i for i, p in enumerate(unique)}
    correct: dict[str, list[bool]] = {"colour": [], "pattern": [], "geometry": [], "geometry_gray": []}
    confusion = [[0] * len(PATTERNS) for _ in PATTERNS]
    for i, options in enumerate(data.prompts):
        scores = image_features[i] @ text_features[[row[p] for p in options]].T
        chosen, answer = int(scores.argmax()), int(data.answer[i])
        correct[data.task[i]].append(chosen == answer)
        if data.task[i] == "pattern":  # its prompts are in PATTERNS order
            confusion[answer][chosen] += 1

    def mean_of(values):
        return float(np.mean(values)) if values else float("nan")

    return Accuracy(
        colour=mean_of(correct["colour"]),
        pattern=mean_of(correct["pattern"]),
        geometry=mean_of(correct["geometry"] + correct["geometry_gray"]),
        geometry_gray=mean_of(correct["geometry_gray"]),
        images=len(data.images),
        pattern_confusion=confusion,
    )
