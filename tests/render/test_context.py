"""The GL context helper: a clear error with the apt line when EGL is missing."""

from __future__ import annotations

import pytest

from cgb.render import context


def test_missing_egl_names_the_fix(monkeypatch):
    def no_egl(**kw):
        raise Exception("libEGL.so: cannot open shared object file")

    monkeypatch.setattr(context.moderngl, "create_context", no_egl)
    with pytest.raises(context.RenderContextError, match="apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri"):
        context._create()


def test_context_is_made_once_per_process():
    a, b = context.get_context(), context.get_context()
    assert a is b
    assert "GL_RENDERER" in context.context_info()
