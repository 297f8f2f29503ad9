"""2-D drawing over the 3-D view in OpenGL 3.3 core: filled rectangles, lines and text.

Rectangles are batched into one vertex buffer per frame; text is rendered by pygame's font module into a texture
once per distinct string and cached, so a panel of sliders costs a few draw calls a frame.
"""

from __future__ import annotations

import os
from collections import OrderedDict

import numpy as np

from puppet.render.shader_source import shader_source

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

Color = tuple[float, float, float, float]


class Overlay:
    """Immediate-mode 2-D drawing in window pixels (origin top left): queue rects and text, then ``flush``."""

    def __init__(self, ctx, font_size: int = 15, cache: int = 512) -> None:
        import pygame

        pygame.font.init()
        self.ctx = ctx
        self.font = pygame.font.Font(None, int(font_size * 1.3))
        self.small = pygame.font.Font(None, int(font_size * 1.1))
        self._rect_prog = ctx.program(
            vertex_shader=shader_source("overlay_rect.vert.glsl"),
            fragment_shader=shader_source("overlay_rect.frag.glsl"),
        )
        self._text_prog = ctx.program(
            vertex_shader=shader_source("overlay_text.vert.glsl"),
            fragment_shader=shader_source("overlay_text.frag.glsl"),
        )
        self._rect_buf = ctx.buffer(reserve=6 * 6 * 4 * 256, dynamic=True)
        self._rect_vao = ctx.vertex_array(self._rect_prog, [(self._rect_buf, "2f 4f", "pos", "color")])
        quad = np.array([0, 0, 1, 0, 0, 1, 1, 1], dtype="f4")
        self._quad = ctx.buffer(quad.tobytes())
        self._text_vao = ctx.vertex_array(self._text_prog, [(self._quad, "2f", "corner")])
        self._rects: list[np.ndarray] = []
        self._texts: list[tuple[str, float, float, Color, bool]] = []
        self._cache: OrderedDict[tuple[str, bool], tuple[object, int, int]] = OrderedDict()
        self._cache_size = cache
        self.drawn: list[tuple[str, float, float, int, int, bool]] = []
        """The text the last :meth:`flush` drew: (string, x, y, width, height, small) per line, for tests."""

    # -- queueing ------------------------------------------------------------------------------------------
    def rect(self, x: float, y: float, w: float, h: float, color: Color) -> None:
        """Queue a filled rectangle."""
        x0, y0, x1, y1 = x, y, x + w, y + h
        c = color
        self._rects.append(
            np.array([x0, y0, *c, x1, y0, *c, x0, y1, *c, x1, y0, *c, x1, y1, *c, x0, y1, *c], dtype="f4")
        )

    def frame(self, x: float, y: float, w: float, h: float, color: Color, width: float = 1.0) -> None:
        """Queue a rectangle outline."""
        self.rect(x, y, w, width, color)
        self.rect(x, y + h - width, w, width, color)
        self.rect(x, y, width, h, color)
        self.rect(x + w - width, y, width, h, color)

    def text(self, s: str, x: float, y: float, color: Color = (1, 1, 1, 1), small: bool = False) -> float:
        """Queue a line of text with its top left at (x, y); returns its width in pixels."""
        _, w, _ = self._texture(s, small)
        self._texts.append((s, x, y, color, small))
        return float(w)

    def text_size(self, s: str, small: bool = False) -> tuple[int, int]:
        """Width and height in pixels of a line of text."""
        font = self.small if small else self.font
        return font.size(s)

    # -- drawing -------------------------------------------------------------------------------------------
    def _texture(self, s: str, small: bool):
        key = (s, small)
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        import moderngl
        import pygame

        font = self.small if small else self.font
        surf = font.render(s or " ", True, (255, 255, 255), (0, 0, 0))  # white on black: red = coverage
        w, h = surf.get_size()
        alpha = pygame.surfarray.array3d(surf)[:, :, 0].T.copy()  # (h, w) coverage, text drawn white
        tex = self.ctx.texture((w, h), 1, np.ascontiguousarray(alpha, dtype="u1").tobytes(), alignment=1)
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)  # one texel a pixel: crisp text
        entry = (tex, w, h)
        self._cache[key] = entry
        if len(self._cache) > self._cache_size:
            _, (old, _, _) = self._cache.popitem(last=False)
            old.release()
        return entry

    def flush(self, width: int, height: int) -> None:
        """Draw everything queued, over whatever is in the framebuffer, then clear the queue."""
        import moderngl

        ctx = self.ctx
        ctx.viewport = (0, 0, width, height)
        ctx.disable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
        if self._rects:
            data = np.concatenate(self._rects)
            if data.nbytes > self._rect_buf.size:
                self._rect_buf.orphan(data.nbytes * 2)
            self._rect_buf.write(data.tobytes())
            self._rect_prog["screen"].value = (float(width), float(height))
            self._rect_vao.render(moderngl.TRIANGLES, vertices=len(data) // 6)
        self._text_prog["screen"].value = (float(width), float(height))
        self.drawn = []
        for s, x, y, color, small in self._texts:
            tex, w, h = self._texture(s, small)
            self.drawn.append((s, x, y, w, h, small))
            tex.use(0)
            self._text_prog["tex"].value = 0
            self._text_prog["box"].value = (float(round(x)), float(round(y)), float(w), float(h))
            self._text_prog["color"].value = tuple(float(v) for v in color)
            self._text_vao.render(moderngl.TRIANGLE_STRIP)
        self._rects.clear()
        self._texts.clear()
        ctx.disable(moderngl.BLEND)

    def release(self) -> None:
        """Free the GL objects."""
        for tex, _, _ in self._cache.values():
            tex.release()
        self._cache.clear()
        for obj in (self._rect_vao, self._text_vao, self._rect_buf, self._quad, self._rect_prog, self._text_prog):
            obj.release()
