"""One iteration of the stylize loop.

The forward of an iteration (:func:`embed_terms`), the reference implementation's recipe: the
field gives every vertex a colour and a displacement; the displaced mesh is re-normalized into
the stylize frame; ``n_views`` cameras (the anchor, and draws around it) see it in colour, and a
fresh draw of cameras sees it in plain gray; the coloured renders get ``--augs`` whole-image
draws and ``--local-augs`` cropped draws, the gray ones ``--displ-augs`` cropped draws, each draw
shared by all views; every image goes through the encoder in one batch. :func:`iteration_step`
adds the loss and its backward. The gray render carries no colour, so its term reaches only the
shared and displacement layers. With ``--material pbr`` the coloured renders (the run's and its
target meshes') are shaded by the material under the studio rig turned anew each iteration
(:func:`~text2mesh.pipeline.render.lights.turned_rig`, drawn after the views), so no highlight or
shadow can settle into the base colour; the gray renders keep the reference's light. With ``--region``, each region adds its own pass of the same
recipe, framed on the region from views around its anchor, whose gradient reaches only its
vertices (:mod:`text2mesh.pipeline.train.regions`); the losses sum. The scene it reads is
:mod:`text2mesh.pipeline.train.prepare`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from text2mesh.errors import ConfigError
from text2mesh.pipeline.field.displacement import displace, renormalize
from text2mesh.pipeline.field.network import FieldOutput, uniform_material
from text2mesh.pipeline.render.cameras import look_at_cameras
from text2mesh.pipeline.render.lights import LightRig, studio_rig, turned_rig
from text2mesh.pipeline.render.shading import Material, render
from text2mesh.pipeline.render.views import Views, sample_views
from text2mesh.pipeline.settings.stylize import StylizeConfig, view_spread
from text2mesh.pipeline.train.augment import augment_views
from text2mesh.pipeline.train.losses import Similarities, stylize_loss
from text2mesh.pipeline.train.prepare import Scene
from text2mesh.pipeline.train.regions import Region, driven_style, framed
from text2mesh.pipeline.train.stopwatch import untimed

__all__ = ["TermEmbeddings", "StepResult", "field_output", "styled_mesh", "stylized_geometry", "embed_terms",
           "iteration_step"]


def field_output(model, scene: Scene, step: float | None = None) -> FieldOutput:
    """The field's colour and displacement of every vertex (welded copies take their group's).

    Args:
        model: the style model.
        scene: the prepared scene.
        step: iterations done, for the progressive encoding (None: every frequency open).
    """
    style = model(scene.vertices, step, scene.heads)
    return style if scene.weld is None else style.take(scene.weld)


def styled_mesh(style: FieldOutput, scene: Scene, color_only: bool = False,
                driven: torch.Tensor | None = None) -> tuple[FieldOutput, torch.Tensor]:
    """``style`` and the displaced, re-normalized vertices [V, 3] it makes (the input's when ``color_only``).

    Args:
        style: the field's output (:func:`field_output`).
        scene: the prepared scene.
        color_only: keep the input geometry.
        driven: [V] bool, the only vertices whose outputs carry a gradient (a region's); None: all.
    """
    style = driven_style(style, driven)
    if color_only:
        return style, scene.vertices
    return style, renormalize(displace(scene.vertices, scene.normals, style.displacement), scene.frame)


def stylized_geometry(model, scene: Scene, step: float | None = None,
                      color_only: bool = False) -> tuple[FieldOutput, torch.Tensor]:
    """The field's output and the displaced, re-normalized vertices [V, 3] (the input's when ``color_only``).

    Args:
        model: the style model.
        scene: the prepared scene.
        step: iterations done, for the progressive encoding (None: every frequency open).
        color_only: keep the input geometry.
    """
    return styled_mesh(field_output(model, scene, step), scene, color_only)


@dataclass
class TermEmbeddings:
    """Encoder outputs of one iteration, per loss term, and what was drawn for them.

    Attributes:
        full: [A, N, D] coloured renders, whole-image augmentation (A draws of N views).
        local: [L, N, D] cropped coloured renders, or None when the term is off.
        displ: [G, N, D] cropped gray renders, or None when the term is off.
        views: the N views of the coloured renders.
        displ_views: the N views of the gray renders, or None.
        warped: per term, the number of its draws that applied the perspective warp.
        mesh_targets: per active term, [draws, M, D] the view-averaged embeddings of the M target
            meshes' renders through the same views and draws (no gradient); empty without mesh targets.
    """

    full: torch.Tensor
    local: torch.Tensor | None
    displ: torch.Tensor | None
    views: Views
    displ_views: Views | None
    warped: dict[str, int]
    mesh_targets: dict[str, torch.Tensor] = field(default_factory=dict)


def _render_views(vertices: torch.Tensor, faces: torch.Tensor, views: Views, *, config: StylizeConfig, size: int,
                  colors: torch.Tensor | None, cull_backfaces: bool = False, material: Material | None = None,
                  lights: LightRig | None = None) -> torch.Tensor:
    """[N, 3, S, S] shaded renders of ``views`` (``colors`` None: plain gray; ``material``: shaded under ``lights``)."""
    cameras = look_at_cameras(views.azimuth, views.elevation, config.views.camera_distance, device=vertices.device)
    image = render(vertices, faces, cameras, size, colors, config.views.background,
                   cull_backfaces=cull_backfaces, material=material, lights=lights).image
    return image.permute(0, 3, 1, 2)


def _render_target_meshes(scene: Scene, views: Views, config: StylizeConfig, gray: bool,
                          lights: LightRig | None = None) -> torch.Tensor | None:
    """[M * N, 3, S, S] renders of the M target meshes from ``views`` (mesh-major), or None; with ``lights``
    (a material run's coloured renders) their colours are the base colour of the field's starting material."""
    if not scene.target_meshes:
        return None
    with torch.no_grad():
        return torch.cat([_render_views(target.vertices, target.faces, views, config=config, size=scene.render_size,
                                        colors=None if gray else target.colors, lights=lights,
                                        material=None if gray or lights is None
                                        else uniform_material(len(target.vertices), target.vertices.device))
                          for target in scene.target_meshes])


def embed_terms(model, scene: Scene, config: StylizeConfig, generator: torch.Generator, *,
                watch=None, step: float | None = None, region: Region | None = None,
                style: FieldOutput | None = None) -> TermEmbeddings:
    """Field, renders, augmentations and one batched encoder call: the forward of an iteration.

    Args:
        model: the style model (StyleField or VertexStyle) on the scene's device.
        scene: the prepared scene.
        config: the run's settings.
        generator: CPU generator of the views and augmentations (advanced by this call).
        watch: optional :class:`Stopwatch` timing the sections field, render, augment, encoder.
        step: iterations done before this one (the progressive encoding); None: all frequencies open.
        region: the renders of one region's term: framed on it, from views around its anchor,
            the gradient reaching its vertices only (no mesh targets); None: the global term
            (the vertices outside every region, ``scene.rest``, when there are regions).
        style: the field's output of this iteration, already computed (:func:`field_output`);
            None: ``model`` is run here.
    """
    watch = watch or untimed
    net, aug = config.network, config.augmentation
    n_views = config.views.n_views
    use_displ = aug.displ_loss and not net.color_only and aug.displ_augs > 0
    spread = view_spread(config.views)
    anchor = scene.anchor if region is None else region.anchor
    with watch("field"):
        if style is None:
            style = field_output(model, scene, step)
        style, displaced = styled_mesh(style, scene, net.color_only, scene.rest if region is None else region.driven)
        if not (torch.isfinite(displaced).all() and torch.isfinite(style.colors).all()):
            # weights blown up by too large a step: say so, rather than let the renderer blame the mesh
            raise ConfigError("the style field's output is no longer finite: the optimisation diverged; "
                              "lower --lr and start again")
    if region is not None:
        displaced = framed(displaced, region)
    with watch("render"):
        views = sample_views(anchor, n_views, spread, generator)
        material = style.material
        lights = None if material is None else turned_rig(studio_rig().to(displaced.device), generator)
        coloured = _render_views(displaced, scene.faces, views, config=config, size=scene.render_size,
                                 colors=None if net.geometry_only else style.colors,
                                 cull_backfaces=scene.cull_backfaces, material=material, lights=lights)
        coloured_targets = _render_target_meshes(scene, views, config, False, lights) if region is None else None
        displ_views = sample_views(anchor, n_views, spread, generator) if use_displ else None
        gray = (_render_views(displaced, scene.faces, displ_views, config=config, size=scene.render_size, colors=None,
                              cull_backfaces=scene.cull_backfaces) if use_displ else None)
        gray_targets = (_render_target_meshes(scene, displ_views, config, gray=True)
                        if use_displ and region is None else None)
    with watch("augment"):
        if aug.augment:
            local_crop = aug.crop_scale if aug.crop else 1.0
            displ_crop = aug.displ_crop_scale if aug.crop else 1.0
            plan = {"full": (coloured, coloured_targets, 1.0, aug.n_augs),
                    "local": (coloured, coloured_targets, local_crop, aug.local_augs),
                    "displ": (gray, gray_targets, displ_crop, aug.displ_augs if use_displ else 0)}
        else:  # every draw would see the same images: each plain render is shown once
            plan = {"full": (coloured, coloured_targets, 1.0, 1), "local": (None, None, 1.0, 0),
                    "displ": (gray, gray_targets, 1.0, 1 if use_displ else 0)}
        batch, target_batch, counts, warped = [], [], {}, {}
        for term, (images, targets, crop, draws) in plan.items():
            counts[term], warped[term] = draws, 0
            for _ in range(draws):
                # the source's renders and the target meshes' share each draw
                shown = images if targets is None else torch.cat([images, targets])
                if aug.augment:
                    shown, draw = augment_views(shown, generator, crop)
                    warped[term] += draw.warped
                batch.append(shown[:n_views])
                if targets is not None:
                    target_batch.append(shown[n_views:])
    with watch("encoder"):
        embeddings = scene.encoder.encode_image(torch.cat(batch))
        if target_batch:
            with torch.no_grad():
                target_embeddings = scene.encoder.encode_image(torch.cat(target_batch).detach()).float()
    active = [t for t in plan if counts[t]]
    per_term = dict(zip(plan, embeddings.split([counts[t] * n_views for t in plan])))
    shaped = {t: (per_term[t].view(counts[t], n_views, -1) if counts[t] else None) for t in plan}
    mesh_targets = {}
    if target_batch:
        meshes = len(scene.target_meshes)
        per_target = target_embeddings.split([counts[t] * meshes * n_views for t in active])
        mesh_targets = {t: e.view(counts[t], meshes, n_views, -1).mean(dim=2) for t, e in zip(active, per_target)}
    return TermEmbeddings(shaped["full"], shaped["local"], shaped["displ"], views, displ_views, warped, mesh_targets)


@dataclass
class StepResult:
    """What one iteration did.

    Attributes:
        similarities: the loss (already back-propagated) and its terms; with regions, the loss is
            the sum of the global and the regions' losses and each term the mean of theirs.
        terms: the embeddings, views and augmentation draws of the global term (of the first
            region when the run has no global target).
        regions: each region's own similarities, by name.
    """

    similarities: Similarities
    terms: TermEmbeddings
    regions: dict[str, Similarities] = field(default_factory=dict)

    def log_fields(self, target_names=()) -> dict:
        """The iteration's views in degrees, its augmentation draws and, given the targets' names,
        the full term's similarity to each target, for log.jsonl."""
        def degrees(views: Views | None):
            if views is None:
                return None
            return [[round(float(a), 4), round(float(e), 4)]
                    for a, e in zip(torch.rad2deg(views.azimuth), torch.rad2deg(views.elevation))]

        terms = self.terms
        draws = {"full": len(terms.full), "local": 0 if terms.local is None else len(terms.local),
                 "displ": 0 if terms.displ is None else len(terms.displ)}
        fields = {"views": degrees(terms.views), "displ_views": degrees(terms.displ_views), "draws": draws,
                  "warped": dict(terms.warped)}
        if target_names:
            fields["sim_targets"] = dict(zip(target_names, self.similarities.per_target))
        if self.regions:
            fields["sim_regions"] = {name: sims.mean for name, sims in self.regions.items()}
        return fields


def iteration_step(model, scene: Scene, config: StylizeConfig, generator: torch.Generator,
                   watch=None, step: float | None = None) -> StepResult:
    """Forward and backward of one iteration (the optimiser step is the caller's).

    Args:
        model: the style model on the scene's device.
        scene: the prepared scene.
        config: the run's settings.
        generator: CPU generator of the views and augmentations.
        watch: optional :class:`Stopwatch` timing field, render, augment, encoder and backward.
        step: iterations done before this one (the progressive encoding); None: all frequencies open.

    Returns:
        The loss (already back-propagated), its terms, the views and the draws.
    """
    if not scene.regions:
        terms = embed_terms(model, scene, config, generator, watch=watch, step=step)
        similarities = stylize_loss(terms.full, terms.local, terms.displ, scene.targets, scene.geometry_targets,
                                    terms.mesh_targets)
        with (watch or untimed)("backward"):
            similarities.loss.backward()
        return StepResult(similarities, terms)
    # The field runs once; the global term (if any) and each region's term back-propagate into its
    # detached output, one after the other (each frees its renders before the next), and the summed
    # gradient goes through the field once at the end.
    with (watch or untimed)("field"):
        computed = field_output(model, scene, step)
    shared = computed.apply(lambda t: t.detach().requires_grad_(t.requires_grad))
    first, results = None, {}
    for region in ([None] if scene.has_global_target else []) + list(scene.regions):
        terms = embed_terms(model, scene, config, generator, watch=watch, step=step, region=region, style=shared)
        if region is None:
            goal, geometry, meshes = scene.targets, scene.geometry_targets, terms.mesh_targets
        else:
            goal, geometry, meshes = region.targets, region.geometry_targets, None
        similarities = stylize_loss(terms.full, terms.local, terms.displ, goal, geometry, meshes)
        with (watch or untimed)("backward"):
            similarities.loss.backward()
        first = terms if first is None else first
        results[None if region is None else region.name] = similarities
    with (watch or untimed)("backward"):
        reached = [(out, leaf.grad) for out, leaf in zip(computed.tensors(), shared.tensors()) if leaf.grad is not None]
        if reached:
            torch.autograd.backward([out for out, _ in reached], [grad for _, grad in reached])
    combined = _combined(list(results.values()), results.get(None))
    return StepResult(combined, first, {name: sims for name, sims in results.items() if name is not None})


def _combined(parts: list[Similarities], global_part: Similarities | None) -> Similarities:
    """One :class:`Similarities` of several terms' (already back-propagated) losses: their sum, each
    term the mean over the parts that have it; ``per_target`` is the global term's."""
    def mean(values):
        values = [v for v in values if v is not None]
        return sum(values) / len(values) if values else None

    return Similarities(loss=torch.stack([p.loss.detach() for p in parts]).sum(),
                        full=mean(p.full for p in parts), local=mean(p.local for p in parts),
                        displ=mean(p.displ for p in parts),
                        per_target=() if global_part is None else global_part.per_target)
