"""The demo encoder's world: procedural styles of meshes, their captions and their vertex fields.

A :class:`Style` names what a caption can say about a stylized mesh: a colour (or two), a pattern,
smooth or bumpy geometry and the object. :func:`vertex_fields` turns a style into what the style
field of the stylize loop produces, a colour and a displacement along the normal for every vertex,
including the smooth low-amplitude colour noise a field has; :func:`caption` says it in words.
Everything is drawn from a ``numpy.random.Generator`` so that a seed gives the same data.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from text2mesh.encoders.demo.vocabulary import COLOURS, MULTICOLOURED, OBJECTS, PATTERNS
from text2mesh.io import mesh_from_arrays, procedural, subdivide_midpoint

__all__ = [
    "COLOURS",
    "PATTERNS",
    "OBJECTS",
    "Style",
    "sample_style",
    "twin_style",
    "caption",
    "training_mesh",
    "VertexFields",
    "vertex_fields",
]

_PATTERN_NOUNS = {"striped": "stripes", "checkered": "checks", "spotted": "spots"}
_SYNONYMS = {"gray": ("gray", "grey")}
_BUMP_WORDS = ("bumpy",)


@dataclass(frozen=True)
class Style:
    """What a caption says about one stylized mesh.

    Attributes:
        object: one of :data:`OBJECTS`.
        pattern: one of :data:`PATTERNS`, or :data:`MULTICOLOURED` (random colour noise).
        colours: one colour name for ``plain``, two for the other patterns; empty for an
            uncoloured render (the plain gray displacement-only render of the stylize loop) and for
            a multicoloured one.
        bumpy: whether the surface is displaced by bumps along its normals.
        seed: seed of the style's own random fields (pattern phase, bumps, colour noise).
        may_be_faint: whether a two-colour pattern may be drawn faint (still forming), as in the
            training data; False draws it at full contrast, for measuring pattern recognition.
    """

    object: str
    pattern: str
    colours: tuple[str, ...]
    bumpy: bool
    seed: int
    may_be_faint: bool = True

    @property
    def uncoloured(self) -> bool:
        return not self.colours and self.pattern != MULTICOLOURED


def sample_style(rng: np.random.Generator, uncoloured_fraction: float = 0.15,
                 multicoloured_fraction: float = 0.05) -> Style:
    """Draw a style: uniform object, pattern, colours (two distinct ones for patterns), geometry.

    Args:
        rng: the source of randomness.
        uncoloured_fraction: probability of a plain gray (displacement-only) style.
        multicoloured_fraction: probability of a random colour-noise style.

    Returns:
        A :class:`Style`.
    """
    names = list(COLOURS)
    obj = OBJECTS[rng.integers(len(OBJECTS))]
    bumpy = bool(rng.random() < 0.5)
    seed = int(rng.integers(2**31))
    roll = rng.random()
    if roll < uncoloured_fraction:
        return Style(obj, "plain", (), bumpy, seed)
    if roll < uncoloured_fraction + multicoloured_fraction:
        return Style(obj, MULTICOLOURED, (), bumpy, seed)
    pattern = PATTERNS[rng.integers(len(PATTERNS))]
    if pattern == "plain":
        return Style(obj, pattern, (names[rng.integers(len(names))],), bumpy, seed)
    first, second = rng.choice(len(names), size=2, replace=False)
    return Style(obj, pattern, (names[first], names[second]), bumpy, seed)


def twin_style(style: Style, rng: np.random.Generator) -> Style:
    """A style that differs from ``style`` in one thing a caption says: geometry or pattern.

    Training batches hold such twins side by side, so that telling smooth from bumpy and one
    pattern from another is needed to match captions (colours and objects alone do not suffice).

    Args:
        style: the original style.
        rng: the source of randomness.

    Returns:
        A :class:`Style` with a new seed and either the other geometry or another pattern with
        the same first colour (uncoloured and multicoloured styles always flip geometry).
    """
    seed = int(rng.integers(2**31))
    if not style.colours or rng.random() < 0.35:
        return Style(style.object, style.pattern, style.colours, not style.bumpy, seed)
    pattern = [p for p in PATTERNS if p != style.pattern][rng.integers(len(PATTERNS) - 1)]
    if pattern == "plain":
        return Style(style.object, pattern, style.colours[:1], style.bumpy, seed)
    if len(style.colours) == 2:
        return Style(style.object, pattern, style.colours, style.bumpy, seed)
    others = [c for c in COLOURS if c != style.colours[0]]
    return Style(style.object, pattern, (style.colours[0], others[rng.integers(len(others))]), style.bumpy, seed)


def _colour_word(name: str, rng: np.random.Generator) -> str:
    options = _SYNONYMS.get(name, (name,))
    return options[rng.integers(len(options))]


def caption(style: Style, rng: np.random.Generator) -> str:
    """A caption of ``style`` in one of several phrasings (words may be left out, never wrong).

    Args:
        style: the style to describe.
        rng: the source of randomness for the phrasing.

    Returns:
        A lower-case caption such as ``"a bumpy blue and yellow striped vase"``.
    """
    r = rng.random
    geometry = _BUMP_WORDS[rng.integers(len(_BUMP_WORDS))] if style.bumpy else ("smooth" if r() < 0.5 else "")
    noun = style.object if r() < 0.7 else ("object" if r() < 0.6 else "shape")
    colours = [_colour_word(c, rng) for c in style.colours]
    if len(colours) == 2 and style.pattern in ("striped", "checkered") and r() < 0.5:
        colours.reverse()  # these patterns do not say which colour is the background
    if style.uncoloured:
        colour_phrase = "gray" if r() < 0.5 else ""
        pattern_word = ""
    elif style.pattern == MULTICOLOURED:
        colour_phrase = ("multicoloured", "colourful", "multicolored")[rng.integers(3)]
        pattern_word = ""
    elif style.pattern == "plain":
        colour_phrase = colours[0]
        pattern_word = "plain" if r() < 0.25 else ""
    else:
        colour_phrase = "" if r() < 0.12 else f"{colours[0]} and {colours[1]}"
        pattern_word = style.pattern
        if colour_phrase and r() < 0.2:  # "a red sphere with blue spots"
            base, other = colours
            words = [w for w in (geometry, base, noun) if w]
            return f"a {' '.join(words)} with {other} {_PATTERN_NOUNS[style.pattern]}"
    adjectives = [geometry, colour_phrase] if r() < 0.7 else [colour_phrase, geometry]
    words = [w for w in (*adjectives, pattern_word, noun) if w]
    text = " ".join(words)
    return f"an {text}" if text[0] in "aeiou" else f"a {text}"


@lru_cache(maxsize=None)
def training_mesh(name: str) -> tuple[np.ndarray, np.ndarray]:
    """A training shape, dense enough (~10k vertices) for stripes and spots in vertex colours.

    Args:
        name: one of :data:`OBJECTS`.

    Returns:
        ``(vertices [V, 3] float32, faces [F, 3] int64)``, inside the unit box (read-only arrays).
    """
    if name == "sphere":
        vertices, faces = procedural.icosphere(subdivisions=5)
    elif name == "cube":
        cube = subdivide_midpoint(mesh_from_arrays(*procedural.cube(), frame=None), 5)
        vertices, faces = cube.vertices, cube.faces
    elif name == "torus":
        vertices, faces = procedural.torus(rings=128, segments=64)
    elif name == "vase":
        vertices, faces = procedural.vase(rows=80, segments=128)
    else:
        raise ValueError(f"unknown training object {name!r}; choose one of {OBJECTS}")
    vertices.setflags(write=False)
    faces.setflags(write=False)
    return vertices, faces


def _fourier_noise(points: np.ndarray, rng: np.random.Generator, sigma: float, channels: int, n: int = 24) -> np.ndarray:
    """A smooth random field ``[V, channels]`` of unit variance: random Fourier features of ``points``."""
    frequencies = rng.normal(0.0, sigma, size=(3, n))
    phases = rng.uniform(0, 2 * math.pi, size=n)
    weights = rng.normal(0.0, 1.0, size=(n, channels)) * math.sqrt(2.0 / n)
    return np.cos(points @ frequencies + phases) @ weights


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


def _separated_points(points: np.ndarray, count: int, spacing: float, rng: np.random.Generator) -> np.ndarray:
    """Up to ``count`` of ``points`` ``[V, 3]``, drawn in random order, no two closer than ``spacing``."""
    candidates = points[rng.permutation(len(points))[:40 * count]]
    # greedy in candidate order: each pick rules out the candidates within spacing of it
    free = np.ones(len(candidates), dtype=bool)
    chosen = []
    while len(chosen) < count and free.any():
        pick = candidates[np.argmax(free)]
        chosen.append(pick)
        free &= np.linalg.norm(candidates - pick, axis=1) >= spacing
    return np.array(chosen)


def _pattern_mask(style: Style, points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Per-vertex weight ``[V]`` in [0, 1] of the second colour (soft-edged, like a field's)."""
    if style.pattern == "plain":
        return np.zeros(len(points))
    if style.pattern == "striped":
        if rng.random() < 0.6:  # mostly horizontal or vertical bands, as people picture stripes
            axis = np.eye(3)[rng.choice([0, 1, 1, 2])]
            direction = axis + rng.normal(0, 0.15, 3)
        else:
            direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        periods = rng.uniform(2.0, 3.5)  # bands per unit length
        wave = np.sin(2 * math.pi * periods * points @ direction + rng.uniform(0, 2 * math.pi))
    elif style.pattern == "checkered":
        rotated = points @ _random_rotation(rng) if rng.random() < 0.5 else points
        periods = rng.uniform(1.5, 2.5)
        phase = rng.uniform(0, 2 * math.pi, 3)
        wave = np.prod(np.sin(2 * math.pi * periods * rotated + phase), axis=1)
        wave = np.sign(wave) * np.abs(wave) ** (1 / 3)
    else:  # spotted: separate round discs of the second colour (polka dots, never merged blobs)
        radius = rng.uniform(0.06, 0.11)
        count = max(int(rng.uniform(0.2, 0.32) * 3.5 / (math.pi * radius**2)), 3)  # shapes' areas are ~3-4
        centres = _separated_points(points, count, 2.6 * radius, rng)
        nearest = np.min(np.linalg.norm(points[:, None, :] - centres[None, :, :], axis=-1), axis=1)
        wave = (radius - nearest) / radius
    sharpness = rng.uniform(6.0, 20.0)
    return 1.0 / (1.0 + np.exp(-sharpness * wave))


def _jittered_colour(name: str, rng: np.random.Generator) -> np.ndarray:
    base = np.asarray(COLOURS[name], dtype=np.float64)
    if name in ("black", "white", "gray"):
        level = base[0] + {"black": 0.06, "white": 0.05, "gray": 0.1}[name] * rng.uniform(-1, 1)
        return np.clip(level + rng.normal(0, 0.015, 3), 0, 1)
    # Colours are a continuum: many samples are washed towards a neutral gray, some only faintly
    # tinted (a field a few steps away from its gray start), so that "redness" grows steadily and
    # steeply from gray and an optimiser starting at gray climbs towards the colour named.
    roll = rng.random()
    if roll < 0.15 and name != "brown":  # faint brown is gray
        strength, neutral = rng.uniform(0.25, 0.5), rng.uniform(0.42, 0.58)
    else:
        strength = rng.uniform(0.5, 0.85) if roll < 0.5 else rng.uniform(0.85, 1.0)
        neutral = rng.uniform(0.35, 0.65)
    colour = neutral + strength * (base - neutral)
    return np.clip(colour * rng.uniform(0.85, 1.08) + rng.normal(0, 0.03, 3), 0, 1)


@dataclass(frozen=True)
class VertexFields:
    """What a style field would give one style's mesh.

    Attributes:
        colours: ``[V, 3]`` float32 in [0, 1], or None for an uncoloured style (the renderer's
            plain gray).
        displacement: ``[V]`` float32 along the normal, in [-0.1, 0.1] like the field's
            ``0.1 * tanh``.
        faint: whether a two-colour pattern was drawn faint (still forming); False for the others.
    """

    colours: np.ndarray | None
    displacement: np.ndarray
    faint: bool


def vertex_fields(style: Style, vertices: np.ndarray, normals: np.ndarray) -> VertexFields:
    """The per-vertex colour and displacement a style field would give ``style``.

    Args:
        style: the style to realise; its ``seed`` fixes all random choices.
        vertices: ``[V, 3]`` float vertex positions in the unit box.
        normals: ``[V, 3]`` float unit vertex normals (unused except for shape checks).

    Returns:
        :class:`VertexFields`.
    """
    if normals.shape != vertices.shape:
        raise ValueError(f"normals {normals.shape} must match vertices {vertices.shape}")
    rng = np.random.default_rng(style.seed)
    points = vertices.astype(np.float64)
    if style.bumpy:
        bumps = _fourier_noise(points, rng, sigma=rng.uniform(6.0, 12.0), channels=1)[:, 0]
        displacement = 0.1 * np.tanh(rng.uniform(0.018, 0.05) * bumps / 0.1)
    else:
        # a field never outputs exactly zero: a whisper of very smooth offset stays "smooth"
        displacement = rng.uniform(0, 0.004) * _fourier_noise(points, rng, sigma=1.5, channels=1)[:, 0]
    if style.uncoloured:
        return VertexFields(None, displacement.astype(np.float32), False)
    if style.pattern == MULTICOLOURED:
        noise = _fourier_noise(points, rng, sigma=rng.uniform(2.0, 12.0), channels=3)
        colours = np.clip(0.5 + rng.uniform(0.25, 0.45) * noise, 0, 1)
        return VertexFields(colours.astype(np.float32), displacement.astype(np.float32), False)
    first = _jittered_colour(style.colours[0], rng)
    second = _jittered_colour(style.colours[-1], rng)
    mask = _pattern_mask(style, points, rng)[:, None]
    # Faint patterns, as a field looks while its pattern is still forming, so that the pattern
    # named grows steadily from a uniform state and an optimiser is led to it: either both
    # colours washed towards one neutral gray (a field a few steps from its gray start), or a
    # blend of the two that varies only a little across the surface (a field that has settled on
    # one colour or on their mix). Without the second kind, optimising toward a two-colour prompt
    # ends in one uniform blend of the colours.
    faint = rng.random() if style.pattern != "plain" else 1.0
    if not style.may_be_faint:  # drawn all the same, so the rest of the fields match training's
        faint = 1.0
    if faint < 0.2:
        strength, neutral = rng.uniform(0.15, 0.5), rng.uniform(0.42, 0.58)
        first, second = (neutral + strength * (colour - neutral) for colour in (first, second))
    elif faint < 0.4:
        contrast = rng.uniform(0.1, 0.5)
        mask = rng.uniform(0.0, 1.0 - contrast) + contrast * mask
    colours = first * (1 - mask) + second * mask
    # smooth field-like colour noise: mostly low amplitude, sometimes higher-frequency
    sigma = rng.choice([1.5, 3.0, 6.0, 10.0])
    amplitude = rng.uniform(0.0, 0.09 if sigma < 5 else 0.05)
    colours = colours + amplitude * _fourier_noise(points, rng, sigma=sigma, channels=3)
    return VertexFields(np.clip(colours, 0, 1).astype(np.float32), displacement.astype(np.float32), bool(faint < 0.4))
