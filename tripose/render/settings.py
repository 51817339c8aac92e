"""What of the renderer shapes its images: one place, free of OpenGL, for the renderer and the
cache keys of rendered sets (a cache hit must not need a GL context)."""
from __future__ import annotations

#: Multisample anti-aliasing samples of the off-screen framebuffer. pyrender fixes 4; tripose
#: renders at ``patch.render_scale`` times the patch side and area-averages down, which already
#: anti-aliases, and on Mesa llvmpipe the 4x MSAA resolve was ~40% of a view's time (128 px:
#: ~250 -> ~380 views/s without it).
MSAA_SAMPLES = 0

#: Ambient light intensity in [0, 1], and the camera-attached directional light's intensity.
AMBIENT, LIGHT = 0.35, 3.0


def render_settings() -> dict:
    """The settings above, for cache keys."""
    return {"msaa": MSAA_SAMPLES, "ambient": AMBIENT, "light": LIGHT}
