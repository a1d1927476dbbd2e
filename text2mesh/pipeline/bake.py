"""``cli.py bake``: the textured copy of a finished run, made afterwards in its folder."""

from __future__ import annotations

from pathlib import Path

from text2mesh.errors import ConfigError
from text2mesh.pipeline.config import check_texture_size, config_from_dict
from text2mesh.pipeline.run.checkpoint import load_field
from text2mesh.pipeline.run.files import FILE_NAMES
from text2mesh.pipeline.run.logs import write_json
from text2mesh.pipeline.run.textured import TexturedResult, texture_style
from text2mesh.pipeline.train.scene import load_source_mesh, mesh_fingerprint

__all__ = ["bake_run"]


def bake_run(run, size: int, mode: str) -> TexturedResult:
    """Bake a finished run's style into textures in its folder (``cli.py bake``); config.json records it.

    Raises:
        ConfigError: an unreadable run, a per-vertex style, or a source mesh file that changed
            since the run (it no longer matches the run's fingerprint).
    """
    check_texture_size(size)
    saved, settings, model = load_field(run, per_vertex_ok=mode == "interpolate")
    config = config_from_dict(saved.config)
    mesh = load_source_mesh(config)
    recorded = saved.config.get("resolved", {}).get("mesh", {}).get("fingerprint")
    if len(mesh.vertices) != saved.n_vertices or (recorded is not None and recorded != mesh_fingerprint(mesh)):
        raise ConfigError(f"{config.mesh} is no longer the mesh {run} was stylized on (it changed since); "
                          f"bake a run of the current file instead")
    out_dir = Path(run).parent if Path(run).is_file() else Path(run)
    result = texture_style(out_dir, mesh, mesh.normalization, model, saved.iteration, settings.network.color_only,
                           size, mode, tuple(saved.anchor), tuple(settings.views.background),
                           settings.output.preview_size)
    saved.config["texture"] = result.record
    write_json(out_dir / FILE_NAMES["config"], saved.config)
    return result
