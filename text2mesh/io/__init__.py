"""Meshes in and out: loading, repair, normalization, subdivision and export."""
