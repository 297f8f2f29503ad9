"""The renderer: the face model drawn by OpenGL 3.3 (moderngl), live in a window or offscreen to PNG and MP4.

``mesh`` (numpy and scipy only) turns a model into a subdivided surface and the bases the GPU blends; ``gl``
draws them (:class:`FaceRenderer`, :class:`Studio`) with the GLSL of ``shaders/`` (``shader_source``), seen by a
``camera`` (:class:`Camera`) and skinned by ``paint`` (a painted map, and a material per part of the shipped
head, whose geometry ``rig`` reads); ``offscreen`` renders without a window (:class:`OffscreenStudio`). The
names are imported on first use, so ``puppet.render.mesh`` needs no OpenGL.
"""

from __future__ import annotations

from typing import Any

from puppet.render.mesh import FaceMesh, levels_for_vertices, subdivision_matrix, vertex_normals

__all__ = [
    "Camera",
    "FaceMesh",
    "FaceRenderer",
    "OffscreenStudio",
    "RenderError",
    "Studio",
    "create_context",
    "levels_for_vertices",
    "subdivision_matrix",
    "vertex_normals",
]

_LAZY = {
    "Camera": "camera",
    "FaceRenderer": "gl",
    "Studio": "gl",
    "OffscreenStudio": "offscreen",
    "RenderError": "offscreen",
    "create_context": "offscreen",
}


def __getattr__(name: str) -> Any:
    """Import the GL parts only when they are asked for."""
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
