"""text2mesh: text-driven neural stylization of triangle meshes.

Subpackages: ``text2mesh.io`` (meshes in and out), ``text2mesh.encoders`` (CLIP and the demo
encoder), ``text2mesh.pipeline`` (rendering, the style field, anchor search, the stylize loop).
Nothing heavy is imported here, so ``import text2mesh`` is cheap.
"""

from text2mesh.errors import Text2MeshError

__all__ = ["Text2MeshError", "__version__"]
__version__ = "0.1.0"
