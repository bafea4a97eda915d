"""Headless OpenGL contexts for silhouette rendering (moderngl on EGL).

A standalone EGL context has no default framebuffer (``ctx.fbo`` is None): every renderer makes
its own renderbuffer + framebuffer. On EGL, leaving moderngl's ``with ctx:`` block makes *no*
context current, and with several contexts in one process the current one is whichever was
entered last, so every draw starts with :func:`activate`.

When no EGL context can be created (no ``libEGL``, no driver), :func:`shared_context` returns
None after one ``warnings.warn`` and the renderers fall back to the CPU rasterizer
(:mod:`scapecap.render.raster`).
"""

from __future__ import annotations

import os
import warnings

_SHARED = None
_PID = None
_FAILED = False
_WARNED = False


def create_context():
    """A new standalone moderngl context on EGL.

    Returns
    -------
    moderngl.Context
        Made current. Raises whatever moderngl raises when EGL is unavailable.
    """
    import moderngl

    ctx = moderngl.create_context(standalone=True, backend="egl", require=330)
    activate(ctx)
    return ctx


def activate(ctx) -> None:
    """Make ``ctx`` the current context of this thread (no matching exit: EGL's exit un-binds)."""
    ctx.mglo.__enter__()


def shared_context():
    """The process-wide EGL context shared by all renderers, or None when EGL is unavailable.

    The first failure emits one ``RuntimeWarning`` (renderers then use the CPU rasterizer);
    later calls return None silently. A process forked after the context was made gets its
    own new context (EGL contexts do not survive ``fork``; renderers made before the fork
    must not be used in the child).
    """
    global _SHARED, _FAILED, _WARNED, _PID
    if _SHARED is not None and _PID == os.getpid():
        return _SHARED
    if _PID != os.getpid():  # a forked child must not use its parent's context
        _SHARED = None
    if _FAILED:
        return None
    try:
        _SHARED = create_context()
        _PID = os.getpid()
    except Exception as exc:  # noqa: BLE001 - any EGL/driver failure means: use the CPU
        _FAILED = True
        if not _WARNED:
            _WARNED = True
            warnings.warn(
                f"no OpenGL (EGL) context ({type(exc).__name__}: {exc}); "
                "silhouettes are drawn by the slower CPU rasterizer",
                RuntimeWarning,
                stacklevel=2,
            )
        return None
    return _SHARED


def renderer_info(ctx) -> str:
    """``GL_RENDERER`` string of a context (e.g. 'llvmpipe (LLVM 15.0.6, 256 bits)')."""
    return str(ctx.info.get("GL_RENDERER", "unknown"))
