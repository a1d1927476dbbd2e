"""text2mesh: text-driven neural stylization of triangle meshes.

The public API::

    import text2mesh

    mesh = text2mesh.load_mesh("vase.obj")                 # read and repair; mesh.report says what was fixed
    encoder = text2mesh.load_encoder("ViT-B-32")           # CLIP weights from open_clip's cache, or "demo"
    config = text2mesh.StylizeConfig(mesh="vase.obj", prompt="a vase made of wicker", out="wicker")
    result = text2mesh.stylize(config, encoder=encoder)    # writes the run into config.out
    styled = text2mesh.apply_style(result.out_dir, text2mesh.load_mesh("vase_fine.obj"))
    text2mesh.save_mesh(styled.mesh, "vase_fine_wicker.glb")

* :func:`load_mesh`, :func:`save_mesh`: meshes in and out (``text2mesh.io``).
* :func:`load_encoder`: CLIP through open_clip, or the built-in demo encoder (``text2mesh.encoders``).
* :class:`StylizeConfig`, :func:`stylize`: one run of the paper's optimisation, every setting a
  field whose docstring is its command-line help.
* :func:`search_anchor`: the view of a mesh that best matches a prompt.
* :func:`apply_style`: a finished run's style evaluated on a mesh of the same object.

Names are resolved on first use, so ``import text2mesh`` (and ``import text2mesh.io``) does not
import torch, open_clip or Open3D.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from text2mesh._lazy import lazy_exports
from text2mesh.errors import Text2MeshError

__all__ = ["load_mesh", "save_mesh", "load_encoder", "StylizeConfig", "stylize", "search_anchor", "apply_style",
           "Text2MeshError", "__version__"]
__version__ = "0.1.0"

_HOMES = {
    "load_mesh": "text2mesh.io",
    "save_mesh": "text2mesh.io",
    "load_encoder": "text2mesh.encoders",
    "StylizeConfig": "text2mesh.pipeline.settings.stylize",
    "stylize": "text2mesh.pipeline.stylize",
    "search_anchor": "text2mesh.pipeline.anchor.search",
    "apply_style": "text2mesh.pipeline.apply",
}

if TYPE_CHECKING:
    from text2mesh.encoders import load_encoder
    from text2mesh.io import load_mesh, save_mesh
    from text2mesh.pipeline.anchor.search import search_anchor
    from text2mesh.pipeline.apply import apply_style
    from text2mesh.pipeline.settings.stylize import StylizeConfig
    from text2mesh.pipeline.stylize import stylize

__getattr__, __dir__ = lazy_exports(__name__, _HOMES, globals())
