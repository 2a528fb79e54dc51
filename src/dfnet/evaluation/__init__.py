"""Evaluation: pose metrics the way the field computes them, pose files, plots and reports."""
