"""Headless RGB-D rendering of scan meshes (moderngl + EGL).

``Renderer(scan, intrinsics).render(pose) -> Frame`` gives colour, z-depth in
metres and the instance-id image in one pass. ``Renderer`` is imported lazily
so that ``import cgb.render`` does not touch OpenGL.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from cgb.render.context import RenderContextError
    from cgb.render.renderer import Renderer

__all__ = ["RenderContextError", "Renderer"]


def __getattr__(name: str):
    if name == "Renderer":
        from cgb.render.renderer import Renderer

        return Renderer
    if name == "RenderContextError":
        from cgb.render.context import RenderContextError

        return RenderContextError
    raise AttributeError(f"module 'cgb.render' has no attribute {name!r}")
