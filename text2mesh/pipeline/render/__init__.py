"""Rendering: cameras and view sets, the differentiable rasterizer and its fragments, shading, and
the Open3D ray-casting backend that checks it and renders the anchor search."""
