"""The run folder: its file names, settings record, checkpoint, logs, scores and finished outputs."""
