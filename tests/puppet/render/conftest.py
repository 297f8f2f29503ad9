"""Fixtures for the renderer tests: the default face model (fitted once per run) and a headless GL context."""

from __future__ import annotations

import functools
import importlib.util
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[3]

if importlib.util.find_spec("puppet") is None:  # running the plain pytest script from a checkout
    sys.path.insert(0, str(REPO_ROOT))


@functools.lru_cache(maxsize=1)
def default_model():
    """The PCA face of the embedded default capture (cached: fitting it takes a few seconds)."""
    from puppet.capture.formats import read_capture
    from puppet.face.fit import build_model
    from puppet.resources import synthetic_capture_path

    model, _ = build_model(read_capture(synthetic_capture_path()))
    return model


@functools.lru_cache(maxsize=1)
def _gl_unavailable() -> str | None:
    """Why no headless OpenGL 3.3 context can be made here (None when one can)."""
    try:
        from puppet.render.offscreen import create_context

        ctx = create_context()
    except Exception as exc:  # RenderError, or moderngl missing its native parts
        return f"no OpenGL 3.3 context: {exc}"
    ctx.release()
    return None


@pytest.fixture(scope="session")
def gl() -> None:
    """Skip the test (or fixture) that asks for this when no headless OpenGL context can be created."""
    reason = _gl_unavailable()
    if reason:
        pytest.skip(reason)


@pytest.fixture(scope="module")
def model():
    """The default face model, shared by every test of a module."""
    return default_model()
