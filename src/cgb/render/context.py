"""One headless OpenGL context per process (moderngl on EGL).

EGL gives a context without a display server: Mesa's llvmpipe on a CPU-only
machine, the vendor's EGL driver where a GPU is present. The context is made
lazily, once per process. Process pools work with the ``spawn`` and
``forkserver`` start methods, and with ``fork`` as long as the parent has not
made a context before forking: Mesa's llvmpipe keeps rasteriser threads per
EGL display, fork does not copy them, and a child that draws on an inherited
display hangs. Such a child gets a ``RenderContextError`` instead.
"""

from __future__ import annotations

import os
import threading

import moderngl

#: The Debian/Ubuntu packages that provide headless EGL with Mesa's software driver.
APT_HINT = "apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri"

#: Lowest OpenGL version the shaders need (gl_PrimitiveID, integer targets, texelFetch).
MIN_GL_VERSION = 330


class RenderContextError(RuntimeError):
    """No usable headless OpenGL context could be created."""


_lock = threading.Lock()
#: Held while a thread has the process's context current (renderers take it per call).
gl_lock = threading.RLock()
_ctx: moderngl.Context | None = None
_ctx_pid: int | None = None
_inherited = False  # this process was forked from one that already had a context


def _after_fork_in_child() -> None:
    global _inherited
    if _ctx is not None:
        _inherited = True


os.register_at_fork(after_in_child=_after_fork_in_child)


def _create() -> moderngl.Context:
    try:
        ctx = moderngl.create_context(standalone=True, backend="egl")
    except Exception as exc:  # moderngl/glcontext raise plain Exceptions
        raise RenderContextError(
            f"cannot create a headless EGL OpenGL context ({exc}). "
            f"On Debian/Ubuntu install the EGL driver with: {APT_HINT}"
        ) from exc
    if ctx.version_code < MIN_GL_VERSION:
        raise RenderContextError(
            f"OpenGL {ctx.version_code} is too old (need >= {MIN_GL_VERSION}); "
            f"renderer {ctx.info.get('GL_RENDERER', '?')}. Try: {APT_HINT}"
        )
    return ctx


def get_context() -> moderngl.Context:
    """The process's GL context, created on first use.

    Use it as ``with gl_lock, ctx:`` around GL calls: that makes it current on
    the calling thread for the block (``Renderer`` does this per call).
    """
    global _ctx, _ctx_pid
    with _lock:
        pid = os.getpid()
        if _ctx is None or _ctx_pid != pid:
            if _inherited:
                raise RenderContextError(
                    "this process was forked after its parent created an OpenGL context; "
                    "the driver's threads do not survive fork, so rendering here would hang. "
                    "Use multiprocessing start method 'spawn' or 'forkserver', or create "
                    "renderers only in the workers."
                )
            _ctx = _create()
            _ctx_pid = pid
        return _ctx


def context_info() -> dict[str, str]:
    """Vendor, renderer and version strings of the process's context."""
    info = get_context().info
    return {k: str(info.get(k, "")) for k in ("GL_VENDOR", "GL_RENDERER", "GL_VERSION")}
