"""Benchmark construction: relations, descriptions, memory frames, test samples."""
