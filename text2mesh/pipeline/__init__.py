"""Cameras, rendering, the neural style field, anchor-view search and the stylize loop."""
