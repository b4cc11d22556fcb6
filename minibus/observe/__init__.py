"""Watching a robot: live view, metrics, graph, rates, run summaries, progress."""
