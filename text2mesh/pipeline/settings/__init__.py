"""The settings of every command: the run's configs, the other commands' and the reference's presets."""
