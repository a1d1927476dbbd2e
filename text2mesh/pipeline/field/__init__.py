"""The neural style field: the network, and the geometry of its displacement and re-normalization."""
