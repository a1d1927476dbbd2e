"""The ``anchor`` command: a mesh file and a prompt to the best view, with its contact sheet and score map."""

from __future__ import annotations

from typing import TYPE_CHECKING

from text2mesh.encoders import load_encoder
from text2mesh.encoders.demo.vocabulary import check_demo_prompt
from text2mesh.io import load_mesh
from text2mesh.pipeline.anchor.report import check_output_path, write_contact_sheet, write_score_map
from text2mesh.pipeline.anchor.search import search_anchor

if TYPE_CHECKING:
    from text2mesh.pipeline.anchor.search import AnchorResult
    from text2mesh.pipeline.settings.stylize import AnchorConfig, EncoderConfig

__all__ = ["anchor_command"]


def anchor_command(mesh_path, prompt: str, config: AnchorConfig, clip: EncoderConfig, *, max_faces: int,
                   up: str | None = None, gray: bool = False, sheet=None, score_map=None) -> AnchorResult:
    """Search the anchor view of the mesh file ``mesh_path`` for ``prompt``, framed as stylize sees it.

    Args:
        mesh_path: the mesh file.
        prompt: the text the view should match.
        config: the search's settings.
        clip: the encoder that scores the views (``pretrained`` "none": random weights, for timing).
        max_faces: refuse meshes with more triangles than this.
        up: the file's up axis (None: its format's convention).
        gray: render plain gray even when the file has vertex colours.
        sheet: where to write the contact sheet of every candidate view (.png; None: nowhere).
        score_map: where to write the mesh coloured by the score of the view facing each vertex (None: nowhere).

    Raises:
        ConfigError: a prompt the demo encoder cannot read, or an output path that cannot be written
            (both said before the search, so that a typo costs nothing).
    """
    if clip.encoder == "demo":
        check_demo_prompt(prompt, "PROMPT", clip.allow_unknown_words)
    if sheet:
        check_output_path(sheet, (".png",), "--sheet")
    if score_map:
        check_output_path(score_map, (".ply", ".obj", ".glb"), "--score-map")
    mesh = load_mesh(mesh_path, max_faces=max_faces, frame="sphere", up=up)
    colors = None if gray else mesh.colors
    pretrained = None if clip.pretrained.lower() == "none" else clip.pretrained
    encoder = load_encoder(clip.encoder, pretrained, weights=clip.clip_weights)
    result = search_anchor(mesh, prompt, encoder, config, colors=colors)
    if sheet:
        write_contact_sheet(mesh, result, sheet, colors=colors)
    if score_map:
        write_score_map(mesh, result, score_map)
    return result
