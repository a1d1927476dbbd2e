"""Image/text encoders: CLIP through open_clip, ONNX export and scoring, the demo encoder."""
