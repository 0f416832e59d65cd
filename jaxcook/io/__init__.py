"""Checkpoints with metadata, run directories, resume."""
