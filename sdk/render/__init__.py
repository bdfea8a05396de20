"""Headless multi-view renderer (ModernGL/EGL), camera rigs and unprojection to vertices."""
from __future__ import annotations

from .cameras import Cameras, fit_rig, look_at, orthographic, perspective, project  # noqa: F401
from .multiview import GeometryRender, Renderer, render_shaded, render_views  # noqa: F401
