"""Image/text encoders: CLIP through open_clip, ONNX export and scoring, the demo encoder.

    from text2mesh.encoders import load_encoder, encode_image_file, onnx_scorer_for
    encoder = load_encoder("ViT-B-32", "openai")          # or load_encoder("demo")
    image_embeddings = encoder.encode_image(renders)      # [B,3,H,W] in [0,1] -> [B,D]
    text_embeddings = encoder.encode_text(["a wicker vase"])
    scores = onnx_scorer_for(encoder).score(views, ["a wicker vase"])   # numpy [B,T] cosines

Names are resolved on first use, so importing this package does not import torch or open_clip.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from text2mesh._lazy import lazy_exports

__all__ = ["Encoder", "load_encoder", "encode_image_file", "export_onnx", "OnnxScorer", "onnx_scorer_for"]

_HOMES = {
    "Encoder": "text2mesh.encoders.clip",
    "load_encoder": "text2mesh.encoders.clip",
    "encode_image_file": "text2mesh.encoders.images",
    "export_onnx": "text2mesh.encoders.onnx_export",
    "onnx_scorer_for": "text2mesh.encoders.onnx_scorer",
    "OnnxScorer": "text2mesh.encoders.onnx_scorer",
}

if TYPE_CHECKING:
    from text2mesh.encoders.clip import Encoder, load_encoder
    from text2mesh.encoders.images import encode_image_file
    from text2mesh.encoders.onnx_export import export_onnx
    from text2mesh.encoders.onnx_scorer import OnnxScorer, onnx_scorer_for

__getattr__, __dir__ = lazy_exports(__name__, _HOMES, globals())
