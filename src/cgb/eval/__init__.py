"""Evaluation: metrics, the resumable runner, the results store and reports."""
