"""Mem-ChangingGrounder (MCG)."""
