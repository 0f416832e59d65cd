"""Evaluation: games between policies, cross-play tables, statistics and plots."""
