"""Metrics of the paper as pure numpy functions over predictions and ground truth (no torch)."""
