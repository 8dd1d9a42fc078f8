"""Headless RGB-D rendering of scan meshes (moderngl + EGL)."""
