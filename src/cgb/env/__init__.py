"""The grounding environment and its cost accounting."""
