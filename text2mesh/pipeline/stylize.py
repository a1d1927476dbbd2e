"""The stylize loop: optimise a neural style field so that renders of the mesh match a target.

:func:`stylize` settles the run (settings, resume, output directory), then repeats the paper's
iteration (:mod:`text2mesh.pipeline.train.step`): Adam on the field, the learning rate decayed
by ``lr_decay`` every ``lr_step`` iterations. SIGINT/SIGTERM stop it between iterations after
saving a checkpoint and the current mesh; ``--resume`` continues bit for bit. After the last
iteration it saves the trained state (meshes, :mod:`~text2mesh.pipeline.run.checkpoint`, log,
:mod:`~text2mesh.pipeline.run.record`) before anything else, then makes the outputs
(:mod:`text2mesh.pipeline.outputs.finishing`); an interrupt there leaves a run ``--resume`` finishes
without retraining. While it trains it keeps a live preview (:mod:`text2mesh.pipeline.run.watch`).
The run reads top to bottom: :mod:`~text2mesh.pipeline.train.prepare` once, then
:mod:`~text2mesh.pipeline.train.step` per iteration, then the finishing; none of them calls back.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch

from text2mesh.cli_flags import leaf_values
from text2mesh.devices import resolve_device
from text2mesh.encoders import load_encoder
from text2mesh.encoders.precision import matmul_precision
from text2mesh.errors import ConfigError
from text2mesh.io.formats import file_up
from text2mesh.io.mesh import check_up
from text2mesh.io.regions import REST
from text2mesh.pipeline.field.displacement import displace
from text2mesh.pipeline.field.build import build_field
from text2mesh.pipeline.field.network import FieldOutput, region_branches
from text2mesh.pipeline.outputs.finishing import FinishingInterrupted, made_outputs, make_outputs
from text2mesh.pipeline.outputs.meshes import save_meshes
from text2mesh.pipeline.outputs.score import FinalScore, multiview_score
from text2mesh.pipeline.progress import progress_bar
from text2mesh.pipeline.render.lights import studio_rig
from text2mesh.pipeline.run.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from text2mesh.pipeline.run.claim import OutputFolder, existing_files
from text2mesh.pipeline.run.folders import RunFolder, checkpoint_file
from text2mesh.pipeline.run.inputs import absolute_inputs, check_inputs, input_digests
from text2mesh.pipeline.run.logs import write_log
from text2mesh.pipeline.run.record import EXPORT_UNFITTED, MeshFrame, Resolved, RunRecord
from text2mesh.pipeline.settings.presets import PRESETS, apply_preset
from text2mesh.pipeline.settings.stylize import RESUME_MAY_SET, StylizeConfig, validate_config, view_spread
from text2mesh.pipeline.run.watch import (
    copy_preview,
    mark_preview_stopped,
    preview_interval,
    set_preview_state,
    write_preview,
)
from text2mesh.pipeline.signals import StopRequest
from text2mesh.pipeline.train.prepare import Scene, mesh_fingerprint, prepare_scene
from text2mesh.pipeline.train.step import field_output, iteration_step, stylized_geometry

__all__ = ["StylizeConfig", "StylizeResult", "stylize", "run_folder"]

_log = logging.getLogger(__name__)


@dataclass
class StylizeResult:
    """What a run did.

    Attributes:
        out_dir: the output directory.
        iterations: optimisation steps done in total.
        completed: False when a signal stopped the run (a resumable checkpoint was saved).
        anchor: (azimuth, elevation) in degrees.
        similarity: mean similarity of the last iteration (None when no iteration ran).
        files: the files written.
        final_score: the clean score of the finished result (None when the run was stopped).
        already_complete: ``--resume`` of a run that had done all its iterations: nothing was done.
        outputs_missing: every iteration is done and saved, but a signal stopped the run before or
            while its outputs were made; ``--resume`` makes them without retraining.
    """

    out_dir: Path
    iterations: int
    completed: bool
    anchor: tuple[float, float]
    similarity: float | None
    files: list[Path]
    final_score: FinalScore | None = None
    already_complete: bool = False
    outputs_missing: bool = False


def _resolve(config: StylizeConfig, given: set[str] | None = None) -> tuple[StylizeConfig, Checkpoint | None]:
    """Merge --resume: the saved settings win, except where the output goes and on which device.

    Returns:
        The run's settings and the checkpoint it resumes from (None for a new run).
    """
    if config.up is not None:
        config = dataclasses.replace(config, up=check_up(config.up))
    values = leaf_values(config)
    if given is None:
        defaults = leaf_values(StylizeConfig())
        given = {name for name, (_, value) in values.items() if value != defaults[name][1]}
    if config.resume is None:
        if not config.mesh:
            raise ConfigError("no mesh given: stylize MESH PROMPT (or --resume DIR)")
        config = apply_preset(config, given)
        config = _rest_as_prompt(config)
        out = run_folder(config)
        return dataclasses.replace(config, mesh=_absolute(config.mesh), out=out, up=config.up or file_up(config.mesh),
                                   target_meshes=tuple(_absolute(path) for path in config.target_meshes),
                                   **absolute_inputs(config)), None
    checkpoint = load_checkpoint(checkpoint_file(config.resume))
    saved = RunRecord.from_json(checkpoint.config, config.resume).config  # old runs: +y up, fp32
    if config.mesh and Path(config.mesh).expanduser().absolute() != Path(saved.mesh):
        raise ConfigError(f"--resume {config.resume} stylized {saved.mesh}, not {config.mesh}; drop MESH to resume")
    if config.prompt is not None and config.prompt != saved.prompt:
        raise ConfigError(f"--resume {config.resume} targets {saved.prompt!r}; drop the PROMPT to resume")
    kept = leaf_values(saved)
    for name in sorted(given - RESUME_MAY_SET):
        flag, value = values[name]
        if value != kept[name][1]:
            raise ConfigError(f"--resume keeps the run's settings: {flag} {_shown(value)} would change its "
                              f"{_shown(kept[name][1])}; drop {flag} or start a new run")
    iterations = saved.optimizer.iterations
    if "iterations" in given:
        iterations = config.optimizer.iterations  # a longer schedule extends the run; StepLR does not depend on it
        if iterations < checkpoint.iteration:
            raise ConfigError(f"--iterations {iterations} is fewer than the {checkpoint.iteration} iterations "
                              f"{config.resume} has done; give at least {checkpoint.iteration}")
    output = dataclasses.replace(saved.output, progress=config.output.progress,  # how the run is shown
                                 preview_every=(config.output.preview_every if "preview_every" in given
                                                else saved.output.preview_every))
    optimizer = dataclasses.replace(saved.optimizer, iterations=iterations)
    resolved = dataclasses.replace(saved, out=run_folder(config), resume=config.resume,
                                   device=config.device, output=output, optimizer=optimizer)
    return resolved, checkpoint


def _rest_as_prompt(config: StylizeConfig) -> StylizeConfig:
    """``--region rest PROMPT`` is the global PROMPT (the style outside every other region)."""
    rest = [prompt for name, prompt in config.regions if name == REST]
    if not rest or config.prompt is not None:  # both given: validation says so
        return config
    return dataclasses.replace(config, prompt=rest[0], regions=tuple(r for r in config.regions if r[0] != REST))


def run_folder(config: StylizeConfig) -> str:
    """Where a run writes: ``--out``, else the folder it resumes, else ``outputs/<mesh name>``."""
    if config.out:
        return config.out
    return config.resume or str(Path("outputs") / Path(config.mesh).stem)


def _absolute(path: str) -> str:
    return str(Path(path).expanduser().absolute())


def _shown(value) -> str:
    items = value if isinstance(value, tuple) else (value,)
    return " ".join(f"{item:g}" if isinstance(item, float) else str(item) for item in items)


def _anchor_source(config: StylizeConfig) -> str:
    if config.views.anchor is None:
        return "searched" if config.prompt else "default front view"
    if config.preset is not None and tuple(config.views.anchor) == PRESETS[config.preset].settings["anchor"]:
        return f"preset {config.preset}"
    return "given"


def _new_record(config: StylizeConfig, scene: Scene, device: torch.device) -> RunRecord:
    views = dataclasses.replace(config.views, anchor=scene.anchor, render_size=scene.render_size)
    mesh = MeshFrame(vertices=int(len(scene.mesh.vertices)), faces=int(len(scene.mesh.faces)),
                     center=[float(c) for c in scene.mesh.normalization.center],
                     scale=float(scene.mesh.normalization.scale), fingerprint=mesh_fingerprint(scene.mesh))
    resolved = Resolved(device=str(device), precision=scene.encoder.precision, anchor_source=_anchor_source(config),
                        encoder={**scene.encoder.describe(), "identity": scene.encoder.identity},
                        targets=list(scene.target_names) + [target.name for target in scene.target_meshes], mesh=mesh,
                        regions=[region.describe() for region in scene.regions] or None,
                        inputs=input_digests(config),
                        lights=studio_rig().to_json() if config.network.material == "pbr" else None)
    if not config.network.color_only:  # the export is fitted by the identity (see apply)
        resolved.export_fit = dict(EXPORT_UNFITTED)
    return RunRecord(dataclasses.replace(config, views=views), resolved)


def _eval_similarity(model, scene: Scene, config: StylizeConfig, judge, step: int) -> float:
    """The evaluation encoder's mean cosine over the 24 evaluation views of the current result."""
    with torch.no_grad():
        style, displaced = stylized_geometry(model, scene, step, config.network.color_only)
        colors = None if config.network.geometry_only else style.colors
        mes, _ = multiview_score(displaced, scene.faces, colors, judge, config.prompt, material=style.material,
                                 camera_distance=config.views.camera_distance, background=config.views.background)
    return mes / 100


def _save_state(state: _RunState, iteration: int, run: RunFolder, *, meshes: bool = True) -> list[Path]:
    """The resumable checkpoint, the current mesh (unless ``meshes`` is False), the log and the record."""
    files = _save_meshes(state, iteration, run) if meshes else []
    checkpoint = Checkpoint(
        config=state.record.to_json(), anchor=state.scene.anchor, iteration=iteration, model=state.model.state_dict(),
        optimizer=state.optimizer.state_dict(), scheduler=state.scheduler.state_dict(),
        generator=state.generator.get_state(), log=state.log, n_vertices=int(len(state.scene.mesh.vertices)),
        encoder=state.scene.encoder.identity)
    save_checkpoint(run.checkpoint, checkpoint)
    write_log(run.log, state.log)
    return files + [run.checkpoint, run.log, run.write_record(state.record)]


def _exported_geometry(state: _RunState, iteration: int) -> tuple[FieldOutput, torch.Tensor]:
    """``(style, vertices [V, 3])`` after ``iteration`` as the run exports them: the field's output
    (colours [V, 3], the material's roughness and metallic [V] with one) and the displaced vertices.

    The reference exports ``v + n d`` in the input's own normalization, not the re-normalized mesh the
    cameras see: undisplaced areas then coincide with the input file, so the result overlays it.
    """
    scene, color_only = state.scene, state.record.config.network.color_only
    with torch.no_grad():
        style = field_output(state.model, scene, iteration)
        if color_only:
            return style, scene.vertices
        return style, displace(scene.vertices, scene.normals, style.displacement)


def _save_meshes(state: _RunState, iteration: int, run: RunFolder) -> list[Path]:
    """mesh.ply/.obj/.glb of the current style (and its material, with one), in the input file's frame."""
    style, vertices = _exported_geometry(state, iteration)
    material = [] if not style.has_material else [style.roughness.cpu().numpy(), style.metallic.cpu().numpy()]
    return save_meshes(state.scene.mesh, vertices.cpu().numpy(), style.colors.cpu().numpy(), run.meshes, *material)


def _write_preview(state: _RunState, iteration: int, total: int, run: RunFolder) -> None:
    """preview.ply and preview.json of the style after ``iteration`` (the live preview of view --follow)."""
    style, vertices = _exported_geometry(state, iteration)
    colors = style.colors
    if not (torch.isfinite(vertices).all() and torch.isfinite(colors).all()):
        return  # a diverged step: the next iteration stops the run and says so; the preview keeps the last good one
    write_preview(run.preview, state.scene.mesh, vertices.cpu().numpy(), colors.cpu().numpy(),
                  iteration=iteration, iterations=total, similarity=state.log[-1]["similarity"])


def stylize(config: StylizeConfig, *, encoder=None, judge=None, given: set[str] | None = None,
            stop: Callable[[], bool] | None = None) -> StylizeResult:
    """Stylize ``config.mesh`` toward ``config.prompt`` and/or ``config.image``; write ``config.out``.

    Args:
        config: the run's settings (see :class:`StylizeConfig`).
        encoder: an already loaded encoder to use instead of loading ``config.clip`` (e.g. for
            several runs in one process); it must match ``config.clip``'s intent.
        judge: likewise, the evaluation encoder of ``config.output.eval_every`` (``eval_encoder``).
        given: names of the settings set explicitly (the CLI passes the flags on its command
            line). With ``config.resume`` these extend (``iterations``) or must match the saved
            run. None: the settings that differ from their defaults.
        stop: polled between iterations; True stops the run as SIGINT/SIGTERM do (a batch
            worker passes its scheduler's cancellation).

    Returns:
        :class:`StylizeResult`; ``completed`` is False when SIGINT/SIGTERM stopped the run, after
        saving a checkpoint that ``--resume`` continues bit for bit.

    Raises:
        Text2MeshError: invalid settings, unreadable mesh or image, unknown or missing encoder,
            unwritable output directory. Nothing is written then.
    """
    config, checkpoint = _resolve(config, given)
    validate_config(config)
    # one spread given on the command line: the resolved (elevation, azimuth) pair is recorded
    config = dataclasses.replace(config, views=dataclasses.replace(config.views, view_sigma=view_spread(config.views)))
    device = resolve_device(config.device)
    continuing = config.resume is not None and Path(config.out).absolute() == Path(config.resume).absolute()
    earlier = None  # the record of the trained state's outputs, when they are what is left to make
    if continuing and checkpoint.iteration >= config.optimizer.iterations:
        earlier = RunFolder(config.out).read_record_or_none() or RunRecord.from_json(checkpoint.config, config.resume)
        if earlier.finished and not earlier.skipped_outputs:  # nothing to do: say so, redo nothing
            last = checkpoint.log[-1]["similarity"] if checkpoint.log else None
            return StylizeResult(Path(config.out), checkpoint.iteration, True, tuple(checkpoint.anchor), last, [],
                                 already_complete=True)
        again = f" (again: {', '.join(earlier.skipped_outputs)})" if earlier.skipped_outputs else ""
        _log.info(f"resuming {config.out}: all {checkpoint.iteration} iterations are done; making the missing "
                  f"outputs{again} (no retraining)")
    elif checkpoint is not None:
        _log.info(f"resuming {config.resume} from iteration {checkpoint.iteration} of {config.optimizer.iterations}")
    run = RunFolder(config.out)
    folder = OutputFolder(run.path, [] if continuing else existing_files(run.files), holds="a stylize run",
                          advice=f"choose another --out, continue it with --resume {config.out}, or replace it with "
                                 f"--overwrite")
    folder.check(config.overwrite)  # before the slow start, and without creating anything
    state = _start(config, device, encoder, judge, checkpoint)

    def resumable() -> bool:  # a failed run leaves nothing behind unless there is something to resume
        return continuing or run.checkpoint.exists()

    # claimed only once the mesh, targets and encoder are accepted: a failed start keeps an earlier
    # run intact; replacing one removes its textured copy too (no stale texture beside the new run)
    with folder.writing(owned=run.trained_files, replaced=run.textured.files if folder.earlier else (),
                        keep=resumable), \
            matmul_precision(state.scene.encoder.precision, device):
        try:
            return _run(config, state, stop, earlier)
        except BaseException:
            mark_preview_stopped(run.preview)  # a failed run's preview does not claim it still runs
            raise

def _warn_short_ramp(config: StylizeConfig) -> None:
    """Warn when the progressive encoding would still be opening frequencies in the second half of the run."""
    net = config.network
    if not (net.progressive and net.fourier and net.field):
        return
    iterations, frequencies = config.optimizer.iterations, net.n_frequencies
    opened_by = 2 * frequencies**2 / iterations  # the ramp's tau K: the step the last frequency opens
    if opened_by <= iterations / 2:
        return
    if opened_by >= iterations:
        pace = f"by its end it has opened {min(frequencies, iterations**2 // (2 * frequencies))} of its {frequencies} frequencies"
    else:
        pace = f"it opens its {frequencies} frequencies over the first {opened_by:.0f} of the {iterations} iterations"
    warnings.warn(f"--iterations {iterations} is short for the progressive encoding: {pace} (2K^2/T), so the result "
                  f"shows little detail; give at least {2 * frequencies} iterations, or --no-progressive for a short "
                  f"run (as make demo does)", UserWarning, stacklevel=3)


@dataclass
class _RunState:
    scene: Scene
    model: torch.nn.Module
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LRScheduler
    generator: torch.Generator
    record: RunRecord
    log: list[dict]
    start: int
    judge: object = None  # the evaluation encoder of --eval-every


def _start(config: StylizeConfig, device: torch.device, encoder, judge,
           saved: Checkpoint | None) -> _RunState:
    """Everything that can fail on user input, before anything is written."""
    if not config.output.eval_every:
        judge = None
    elif judge is None:  # before the mesh: missing weights are refused first, naming --eval-encoder
        _log.info(f"loading the evaluation encoder {config.output.eval_encoder}")
        judge = load_encoder(config.output.eval_encoder, config.output.eval_pretrained, device=device,
                             flag="--eval-encoder")
    if judge is not None:
        judge = judge.at_precision(config.clip.precision)
    earlier = None if saved is None else RunRecord.from_json(saved.config, config.resume)
    if earlier is not None:  # the files it read are the ones it read then, its regions framed as they were
        check_inputs(earlier.config, earlier.resolved.inputs, f"--resume {config.resume}")
    recorded = None if earlier is None else earlier.resolved.regions  # kept anchors, faces checked
    scene = prepare_scene(config, device, encoder, recorded_regions=recorded)
    if saved is None:  # once the inputs are accepted; a resumed run keeps the ramp it began with
        _warn_short_ramp(config)
    conditioning = scene.conditioning
    model = build_field(config.network, scene.vertices.cpu(), config.optimizer.seed, config.optimizer.iterations,
                        branches=region_branches(config), heads=scene.heads,
                        conditioning=None if conditioning is None else conditioning.embeddings,
                        conditions=None if conditioning is None or conditioning.rows is None
                        else conditioning.rows.cpu()).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.optimizer.lr)
    scheduler = torch.optim.lr_scheduler.StepLR(optimizer, config.optimizer.lr_step, config.optimizer.lr_decay)
    generator = torch.Generator().manual_seed(config.optimizer.seed)
    record = _new_record(config, scene, device)
    state = _RunState(scene, model, optimizer, scheduler, generator, record, [], 0, judge)
    if saved is not None:
        if saved.n_vertices != len(scene.mesh.vertices):
            raise ConfigError(f"--resume {config.resume}: the mesh now has {len(scene.mesh.vertices)} vertices, "
                              f"the run had {saved.n_vertices}; start a new run")
        if saved.encoder != scene.encoder.identity:
            raise ConfigError(f"--resume {config.resume} was made with other encoder weights; start a new run")
        try:
            model.load_state_dict(saved.model)
        except RuntimeError:
            raise ConfigError(f"--resume {config.resume}: its style field has another layout (an earlier version "
                              f"of text2mesh made it); start a new run") from None
        optimizer.load_state_dict(saved.optimizer)
        scheduler.load_state_dict(saved.scheduler)
        generator.set_state(saved.generator)
        record.resolved.anchor_source = earlier.resolved.anchor_source
        state.log, state.start = list(saved.log), saved.iteration
    source = record.resolved.anchor_source
    if source == "default front view":
        source += " of a run without a text target; give --anchor AZIM ELEV for another"
    _log.info(f"anchor: azimuth {scene.anchor[0]:.1f}, elevation {scene.anchor[1]:.1f} ({source})")
    return state


def _run(config: StylizeConfig, state: _RunState, requested: Callable[[], bool] | None,
         earlier: RunRecord | None) -> StylizeResult:
    """Train from ``state.start`` to the end, save, make the outputs (those ``earlier`` lacks, when given)."""
    scene, model, optimizer, scheduler, generator = (state.scene, state.model, state.optimizer,
                                                     state.scheduler, state.generator)
    log, start = state.log, state.start
    run = RunFolder(config.out)
    total = config.optimizer.iterations
    write_log(run.log, log)
    run.write_record(state.record)  # from the start: a live view of the run reads its up axis and anchor
    trained = start
    every = preview_interval(config.output.preview_every, total)
    with StopRequest(requested) as stop, open(run.log, "a") as live_log, \
            progress_bar(total, start=start, description="stylize", units="iterations",
                         enabled=config.output.progress) as bar:
        for iteration in range(start, total):
            began = time.perf_counter()
            lr = optimizer.param_groups[0]["lr"]
            optimizer.zero_grad(set_to_none=True)
            step = iteration_step(model, scene, config, generator, step=iteration)
            optimizer.step()
            scheduler.step()
            sims = step.similarities
            if not math.isfinite(float(sims.loss.detach())):
                raise ConfigError(f"the optimisation diverged at iteration {iteration + 1} (the loss is not finite); "
                                  f"lower --lr (it was {lr:g}) and start again")
            entry = {"iteration": iteration + 1, "loss": float(sims.loss.detach()), "sim_full": sims.full,
                     "sim_local": sims.local, "sim_displ": sims.displ, "similarity": sims.mean, "lr": lr,
                     "seconds": time.perf_counter() - began, **step.log_fields(state.record.resolved.targets)}
            if state.judge is not None and (iteration + 1) % config.output.eval_every == 0:
                entry["eval_similarity"] = _eval_similarity(model, scene, config, state.judge, iteration + 1)
            log.append(entry)
            live_log.write(json.dumps(entry, sort_keys=True) + "\n")
            live_log.flush()
            bar.set_postfix(similarity=f"{sims.mean:.4f}")
            bar.update(1)
            trained = iteration + 1
            if every and trained % every == 0 and trained < total:  # the last one is mesh.ply's copy
                _write_preview(state, trained, total, run)
            if stop.stopping:
                break
        # The trained state first, still under the stop request (a signal now waits for it): an
        # interrupt while the outputs are made then loses nothing, --resume makes them.
        # a resumed run with every iteration done keeps the meshes it saved (only outputs are missing),
        # and the record of how they were exported (a version that re-fitted them may have made them)
        if earlier is not None:
            state.record.resolved.export_fit = earlier.resolved.export_fit
        files = _save_state(state, trained, run, meshes=earlier is None)
        stopped = stop.stopping  # also a request that came during the last iteration's bookkeeping
    similarity = log[-1]["similarity"] if log else None
    shown = {"iteration": trained, "iterations": total, "similarity": similarity}
    if every:
        copy_preview(run.preview, run.mesh_ply, "stopped" if stopped else "finishing", **shown)
    if stopped:
        return StylizeResult(run.path, trained, False, scene.anchor, similarity, files,
                             outputs_missing=trained >= total)
    made = ([] if earlier is None else
            made_outputs(run, earlier.outputs_made or (), earlier.texture))
    try:
        finished = make_outputs(model, scene, config, run, total, log, made=made,
                                texture=None if earlier is None else earlier.texture)
        state.record.final_score = finished.score.to_json()
        state.record.texture = finished.texture
        state.record.skipped_outputs = finished.skipped or None
        state.record.outputs_made = finished.made
        files += _save_state(state, total, run, meshes=False)
    except FinishingInterrupted as interrupt:  # the run is saved, only the outputs are missing
        state.record.texture, state.record.outputs_made = interrupt.texture, interrupt.made
        run.write_record(state.record)  # what was made, so that --resume makes only the rest
        if every:
            set_preview_state(run.preview, "stopped", **shown)
        return StylizeResult(run.path, total, False, scene.anchor, similarity, files, outputs_missing=True)
    if every:
        set_preview_state(run.preview, "finished", **shown)
    return StylizeResult(run.path, total, True, scene.anchor, similarity, list(dict.fromkeys(files + finished.files)),
                         finished.score)
