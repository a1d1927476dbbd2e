"""Rendering: cameras and view sets, the differentiable view rasterizer and its fragments, the UV-space
rasterizer of texture bakes (both chunked by one routine), shading, and the Open3D ray-casting backend
that checks the view rasterizer and renders the anchor search."""
