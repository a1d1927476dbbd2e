"""The outputs of a trained run: the final score, render.png, turntable.gif, the textured copy and the plot.

The loop saves the trained state (meshes, ``field.pt``, log, settings) before it calls
:func:`make_outputs`, so an interrupt here loses nothing: ``--resume`` makes the outputs again
without retraining, and only the outputs that are missing: an interrupt raises
:class:`FinishingInterrupted`, which names the outputs made before it (the run's record keeps them).
The clean final score and ``render.png`` are the run's result; the turntable, the textured copy and
the plot are optional: one that fails is named in a warning and the others are still made (a later
``--resume`` tries it again). Each step that can take seconds says what it is doing.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from pathlib import Path

import torch

from text2mesh.io.images import save_gif, save_png
from text2mesh.pipeline.outputs.score import FinalScore, final_score, region_scores
from text2mesh.pipeline.outputs.textured import texture_style
from text2mesh.pipeline.render.preview import anchor_preview, previews
from text2mesh.pipeline.render.views import turntable_views
from text2mesh.pipeline.run.folders import RunFolder
from text2mesh.pipeline.run.logs import plot_log
from text2mesh.pipeline.settings.stylize import StylizeConfig
from text2mesh.pipeline.train.prepare import Scene
from text2mesh.pipeline.train.step import stylized_geometry

__all__ = ["FinishedOutputs", "FinishingInterrupted", "TEXTURED_COPY", "make_outputs", "made_outputs"]

_log = logging.getLogger(__name__)

TEXTURED_COPY = "the textured copy"
"""The name of the textured copy's output (its files go or stay together); the others are named by their file."""


@dataclass
class FinishedOutputs:
    """What :func:`make_outputs` made.

    Attributes:
        files: the files written.
        score: the clean final score of the result.
        texture: the textured copy's record for config.json (None: none was made).
        skipped: ``{output: why}`` for each optional output that failed.
        made: the outputs there now, made by this call or an earlier one (``render.png``,
            ``turntable.gif``, :data:`TEXTURED_COPY`, ``loss.png``), in the order they are made.
    """

    files: list[Path]
    score: FinalScore
    texture: dict | None = None
    skipped: dict[str, str] = field(default_factory=dict)
    made: list[str] = field(default_factory=list)


class FinishingInterrupted(KeyboardInterrupt):
    """A signal stopped :func:`make_outputs`; ``made`` and ``texture`` are what it had finished."""

    def __init__(self, made: list[str], texture: dict | None):
        super().__init__()
        self.made, self.texture = made, texture


def made_outputs(run: RunFolder, made: Collection[str], texture: dict | None) -> list[str]:
    """The outputs of ``made`` (an earlier call's, for the same trained state) whose files are all still there."""
    files = {path.name: path for path in (run.render, run.turntable, run.plot)}

    def present(name: str) -> bool:
        if name == TEXTURED_COPY:
            return texture is not None and run.textured.complete(material="material" in texture)
        return name in files and files[name].is_file()

    return [name for name in made if present(name)]


def _optional(name: str, make: Callable[[], list[Path]], skipped: dict[str, str]) -> list[Path]:
    """``make()``, or [] with a warning naming ``name`` when it fails (the other outputs are still made)."""
    try:
        return make()
    except Exception as error:  # noqa: BLE001 - any failure of an optional output is reported, not fatal
        why = f"{type(error).__name__}: {str(error)[:160]}"
        skipped[name] = why
        warnings.warn(f"{name} was not made ({why}); the other outputs are", UserWarning, stacklevel=3)
        return []


def make_outputs(model, scene: Scene, config: StylizeConfig, run: RunFolder, step: int, log: list[dict], *,
                 made: Collection[str] = (), texture: dict | None = None) -> FinishedOutputs:
    """Make a trained run's outputs in ``run`` from the style ``model`` after ``step`` iterations.

    Args:
        model: the trained style model.
        scene: the run's scene.
        config: the run's settings.
        run: the run folder.
        step: the iterations done (for the progressive encoding).
        log: the run's log records, for loss.png.
        made: outputs an earlier, interrupted call made for this trained state (:func:`made_outputs`),
            not made again; the final score, which goes into config.json last, always is.
        texture: the textured copy's record, when ``made`` holds it.

    Raises:
        FinishingInterrupted: a signal came; it names what was made before it.
    """
    done = list(made)
    outputs = FinishedOutputs([], None, texture if TEXTURED_COPY in done else None, {}, done)
    try:
        _make(model, scene, config, run, step, log, outputs)
    except KeyboardInterrupt as interrupt:
        raise FinishingInterrupted(outputs.made, outputs.texture) from interrupt
    return outputs


def _make(model, scene: Scene, config: StylizeConfig, run: RunFolder, step: int, log: list[dict],
          outputs: FinishedOutputs) -> None:
    """:func:`make_outputs`' work, recording each output in ``outputs`` as soon as it is there."""
    def wanted(name: str) -> bool:
        return name not in outputs.made

    def made(name: str, files: list[Path]) -> None:
        outputs.files += files
        if files:
            outputs.made.append(name)

    with torch.no_grad():
        style, displaced = stylized_geometry(model, scene, step, config.network.color_only)
        colors = None if config.network.geometry_only else style.colors
        render = run.render
        _log.info("finishing: the final score (8 clean views)" + (f" and {render.name}" if wanted(render.name) else ""))
        ring = {"image_size": scene.render_size, "camera_distance": config.views.camera_distance,
                "background": config.views.background}
        material = style.material  # a material is shown under the studio rig
        score = final_score(displaced, scene.faces, colors, scene.encoder, targets=scene.targets,
                            names=scene.target_names, anchor=scene.anchor, target_meshes=scene.target_meshes,
                            material=material, **ring)
        score.regions = region_scores(displaced, scene.faces, colors, scene.encoder, scene.regions, material=material,
                                      **ring)
        outputs.score = score
        background = config.views.background
        if wanted(render.name):
            made(render.name, [save_png(render, anchor_preview(
                displaced, scene.faces, style.colors, scene.anchor, config.output.preview_size, background,
                material=material))])
        count = config.output.turntable_frames
        gif = run.turntable
        if count and wanted(gif.name):
            _log.info(f"finishing: turntable.gif ({count} frames)")

            def turntable() -> list[Path]:
                save_gif(gif, previews(displaced, scene.faces, style.colors, turntable_views(scene.anchor, count),
                                       config.output.turntable_size, background, material=material))
                return [gif]

            made(gif.name, _optional(gif.name, turntable, outputs.skipped))
    if config.output.texture and wanted(TEXTURED_COPY):
        _log.info(f"finishing: the textured copy ({config.output.texture} texels, {config.output.bake} bake)")

        def textured() -> list[Path]:
            try:
                result = texture_style(run.textured, scene.mesh, scene.mesh.normalization, model, iteration=step,
                                       color_only=config.network.color_only, size=config.output.texture,
                                       mode=config.output.bake, anchor=scene.anchor,
                                       background=config.views.background, preview_size=config.output.preview_size,
                                       progress=config.output.progress)
            except BaseException:  # no half of a textured copy: its files go or stay together
                for path in run.textured.files:
                    path.unlink(missing_ok=True)
                raise
            outputs.texture = result.record
            return result.files

        made(TEXTURED_COPY, _optional(TEXTURED_COPY, textured, outputs.skipped))
    plot = run.plot
    if log and wanted(plot.name):
        def plotted() -> list[Path]:
            plot_log(plot, log)
            return [plot]

        made(plot.name, _optional(plot.name, plotted, outputs.skipped))
