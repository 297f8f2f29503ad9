"""The GLSL of the renderer and the studio overlay, read from the package's ``shaders/*.glsl`` files.

Files are named ``<name>.<stage>.glsl`` (``vert``, ``geom``, ``frag``); ``<name>.inc.glsl`` are shared snippets,
pulled in by a line ``#include "<file>"`` (GLSL has no includes of its own). One file may hold several variants
of a shader, chosen by ``#if`` on a macro that :func:`with_defines` sets. Pure Python: no OpenGL needed.
"""

from __future__ import annotations

import functools
import re
from importlib.resources import files

__all__ = ["shader_source", "with_defines"]

_INCLUDE = re.compile(r'^[ \t]*#include[ \t]+"([^"]+)"[ \t]*(?:\n|$)', re.MULTILINE)


@functools.lru_cache(maxsize=64)
def _read(name: str) -> str:
    return (files("puppet.render") / "shaders" / name).read_text(encoding="utf-8")


@functools.lru_cache(maxsize=64)
def shader_source(name: str) -> str:
    """The source of ``shaders/<name>`` (e.g. ``"surface.frag.glsl"``) with its ``#include`` lines expanded."""
    return _expand(name, ())


def with_defines(source: str, **defines: int) -> str:
    """``source`` with a ``#define NAME value`` line for each keyword after its ``#version`` line (which must come
    first): a variant of one shader file compiled without the branches it does not take."""
    head, sep, body = source.partition("\n")
    if not head.startswith("#version"):
        raise ValueError("a shader must start with its #version line")
    lines = "".join(f"#define {name} {int(value)}\n" for name, value in defines.items())
    return head + sep + lines + body


def _expand(name: str, stack: tuple[str, ...]) -> str:
    if name in stack:
        raise ValueError(f"shader include cycle: {' -> '.join((*stack, name))}")
    text = _read(name)

    def include(m: re.Match[str]) -> str:
        body = _expand(m.group(1), (*stack, name))
        return body if body.endswith("\n") else body + "\n"

    return _INCLUDE.sub(include, text)
