"""The outputs of a trained run: the final score, render.png, turntable.gif, the textured copy and the plot.

The loop saves the trained state (meshes, ``field.pt``, log, settings) before it calls
:func:`make_outputs`, so an interrupt here loses nothing: ``--resume`` makes the outputs again
without retraining. The clean final score and ``render.png`` are the run's result; the turntable,
the textured copy and the plot are optional: one that fails is named in a warning and the others
are still made. Each step that can take seconds says what it is doing.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import torch

from text2mesh.io.images import save_gif, save_png
from text2mesh.pipeline.config import StylizeConfig
from text2mesh.pipeline.render.preview import anchor_preview, previews
from text2mesh.pipeline.render.views import turntable_views
from text2mesh.pipeline.run.files import FILE_NAMES, TEXTURE_FILES
from text2mesh.pipeline.run.logs import plot_log
from text2mesh.pipeline.run.score import FinalScore, final_score, region_scores
from text2mesh.pipeline.run.textured import texture_style
from text2mesh.pipeline.train.prepare import Scene
from text2mesh.pipeline.train.step import stylized_geometry

__all__ = ["FinishedOutputs", "make_outputs"]

_log = logging.getLogger(__name__)

@dataclass
class FinishedOutputs:
    """What :func:`make_outputs` made.

    Attributes:
        files: the files written.
        score: the clean final score of the result.
        texture: the textured copy's record for config.json (None: none was made).
        skipped: ``{output: why}`` for each optional output that failed.
    """

    files: list[Path]
    score: FinalScore
    texture: dict | None = None
    skipped: dict[str, str] = field(default_factory=dict)


def _optional(name: str, make: Callable[[], list[Path]], skipped: dict[str, str]) -> list[Path]:
    """``make()``, or [] with a warning naming ``name`` when it fails (the other outputs are still made)."""
    try:
        return make()
    except Exception as error:  # noqa: BLE001 - any failure of an optional output is reported, not fatal
        why = f"{type(error).__name__}: {str(error)[:160]}"
        skipped[name] = why
        warnings.warn(f"{name} was not made ({why}); the other outputs are", UserWarning, stacklevel=3)
        return []


def make_outputs(model, scene: Scene, config: StylizeConfig, out_dir: Path, step: int,
                 log: list[dict]) -> FinishedOutputs:
    """Make a trained run's outputs in ``out_dir`` from the style ``model`` after ``step`` iterations.

    Args:
        model: the trained style model.
        scene: the run's scene.
        config: the run's settings.
        out_dir: the run folder.
        step: the iterations done (for the progressive encoding).
        log: the run's log records, for loss.png.
    """
    skipped: dict[str, str] = {}
    with torch.no_grad():
        style, displaced = stylized_geometry(model, scene, step, config.network.color_only)
        colors = None if config.network.geometry_only else style.colors
        _log.info("finishing: the final score (8 clean views) and render.png")
        ring = {"image_size": scene.render_size, "camera_distance": config.views.camera_distance,
                "background": config.views.background}
        score = final_score(displaced, scene.faces, colors, scene.encoder, targets=scene.targets,
                            names=scene.target_names, anchor=scene.anchor, target_meshes=scene.target_meshes, **ring)
        score.regions = region_scores(displaced, scene.faces, colors, scene.encoder, scene.regions, **ring)
        background = config.views.background
        files = [save_png(out_dir / FILE_NAMES["render"], anchor_preview(
            displaced, scene.faces, style.colors, scene.anchor, config.output.preview_size, background))]
        count = config.output.turntable_frames
        if count:
            _log.info(f"finishing: turntable.gif ({count} frames)")
            gif = out_dir / FILE_NAMES["turntable"]

            def turntable() -> list[Path]:
                save_gif(gif, previews(displaced, scene.faces, style.colors, turntable_views(scene.anchor, count),
                                       config.output.turntable_size, background))
                return [gif]

            files += _optional(gif.name, turntable, skipped)
    texture = None
    if config.output.texture:
        _log.info(f"finishing: the textured copy ({config.output.texture} texels, {config.output.bake} bake)")
        made = []

        def textured() -> list[Path]:
            try:
                result = texture_style(out_dir, scene.mesh, scene.mesh.normalization, model, iteration=step,
                                       color_only=config.network.color_only, size=config.output.texture,
                                       mode=config.output.bake, anchor=scene.anchor,
                                       background=config.views.background, preview_size=config.output.preview_size,
                                       progress=config.output.progress)
            except Exception:  # no half of a textured copy: its files go or stay together
                for name in TEXTURE_FILES.values():
                    (out_dir / name).unlink(missing_ok=True)
                raise
            made.append(result.record)
            return result.files

        files += _optional("the textured copy", textured, skipped)
        texture = made[0] if made else None
    if log:
        plot = out_dir / FILE_NAMES["plot"]

        def plotted() -> list[Path]:
            plot_log(plot, log)
            return [plot]

        files += _optional(plot.name, plotted, skipped)
    return FinishedOutputs(files, score, texture, skipped)
