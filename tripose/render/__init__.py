"""Rendering: mesh loading and the headless pyrender renderer (the only OpenGL code)."""
