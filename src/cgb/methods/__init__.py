"""Grounding methods: VLM-Grounder core, baselines and Mem-ChangingGrounder."""
