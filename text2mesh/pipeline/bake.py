"""``cli.py bake``: the textured copy of a finished run, made afterwards in its folder."""

from __future__ import annotations


from text2mesh.errors import ConfigError
from text2mesh.pipeline.field.network import region_branches
from text2mesh.pipeline.outputs.textured import TexturedResult, texture_style
from text2mesh.pipeline.run.folders import RunFolder, load_field
from text2mesh.pipeline.settings.stylize import check_texture_size
from text2mesh.pipeline.train.prepare import load_source_mesh, mesh_fingerprint

__all__ = ["bake_run"]


def bake_run(run, size: int, mode: str) -> TexturedResult:
    """Bake a finished run's style into textures in its folder (``cli.py bake``); config.json records it.

    Raises:
        ConfigError: an unreadable run, a per-vertex style, or a source mesh file that changed
            since the run (it no longer matches the run's fingerprint).
    """
    check_texture_size(size)
    saved, record, model = load_field(run, per_vertex_ok=mode == "interpolate")
    config = record.config
    if mode == "field" and config.regions and config.network.architecture == "xmesh":
        raise ConfigError(f"{run} conditioned each region's vertices on its own prompt (--field xmesh), defined at its "
                          f"vertices only: --bake field cannot sample it between them; use --bake interpolate")
    if mode == "field" and region_branches(config) > 1:
        raise ConfigError(f"{run} styled its regions with one branch each, defined at its vertices only: --bake field "
                          f"cannot sample it between them; use --bake interpolate")
    mesh = load_source_mesh(config)
    recorded = None if record.resolved.mesh is None else record.resolved.mesh.fingerprint
    if len(mesh.vertices) != saved.n_vertices or (recorded is not None and recorded != mesh_fingerprint(mesh)):
        raise ConfigError(f"{config.mesh} is no longer the mesh {run} was stylized on (it changed since); "
                          f"bake a run of the current file instead")
    folder = RunFolder.holding(run)
    result = texture_style(folder.textured, mesh, mesh.normalization, model, iteration=saved.iteration,
                           color_only=config.network.color_only, size=size, mode=mode, anchor=tuple(saved.anchor),
                           background=record.background, preview_size=config.output.preview_size)
    record.texture = result.record
    folder.write_record(record)
    return result
