"""Rendering without a window: stills and H.264 videos of one face or two side by side, from a headless context.

An :class:`OffscreenStudio` owns a standalone OpenGL 3.3 context (EGL first, so no display is needed), draws the
:class:`~puppet.render.gl.Studio` into a multisampled framebuffer, resolves it (painting the backdrop behind the
faces in the same pass) and reads the pixels back. The
same coefficients always give the same pixels: nothing depends on time or on what was drawn before.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import moderngl
import numpy as np

from puppet.capture.layout import FaceLayout
from puppet.errors import FacepuppetError
from puppet.face.model import FaceModel
from puppet.render.camera import Camera
from puppet.render.gl import DEFAULT_BACKGROUND, MODES, FaceRenderer, Studio
from puppet.render.shader_source import shader_source

__all__ = ["EGL_PACKAGES", "OffscreenStudio", "RenderError", "create_context"]

EGL_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri"
"""The Debian/Ubuntu packages that give a headless EGL OpenGL (Mesa's llvmpipe where there is no GPU)."""


class RenderError(FacepuppetError, RuntimeError):
    """No OpenGL 3.3 context could be made, or a render could not be written; the message says what to do."""


def create_context(require: int = 330) -> moderngl.Context:
    """A standalone (headless) OpenGL context: EGL, else the platform default (GLX needs a display).

    Raises :class:`RenderError` naming the system packages that provide EGL when neither works.
    """
    errors = []
    for kwargs in ({"backend": "egl"}, {}):
        try:
            return moderngl.create_standalone_context(require=require, **kwargs)
        except Exception as exc:  # glcontext raises plain Exceptions of several kinds
            errors.append(f"{kwargs.get('backend', 'default')}: {exc}")
    raise RenderError(
        f"could not create an OpenGL {require // 100}.{require % 100 // 10} context ({'; '.join(errors)}). "
        f"Headless rendering needs EGL: on Debian or Ubuntu install {EGL_PACKAGES}"
    )


def release_egl_thread() -> None:
    """Unbind any EGL context from this thread, so that a GLX window (pygame under X) can make its own current.

    With Mesa, a thread that has used EGL keeps it bound, and the next ``glXMakeCurrent`` fails with BadAccess; a
    process that rendered offscreen and then opens the studio window (the test suite, a render before a take)
    must let go first. A no-op where libEGL is absent or nothing is bound.
    """
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("EGL") or "libEGL.so.1"
    try:
        egl = ctypes.CDLL(name)
    except OSError:
        return
    egl.eglGetCurrentDisplay.restype = ctypes.c_void_p
    egl.eglMakeCurrent.argtypes = [ctypes.c_void_p] * 4
    display = egl.eglGetCurrentDisplay()
    if display:
        egl.eglMakeCurrent(display, None, None, None)
    egl.eglReleaseThread()


IMAGE_FORMATS = {".png": "PNG", ".jpg": "JPEG", ".jpeg": "JPEG"}
"""The picture formats a rendered frame is written in, by extension."""


def save_image(path: str | Path, image: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 image in the format of ``path``'s extension (:data:`IMAGE_FORMATS`; PNG else)."""
    from PIL import Image

    fmt = IMAGE_FORMATS.get(Path(path).suffix.lower(), "PNG")
    Image.fromarray(image).save(path, format=fmt, **({"quality": 92} if fmt == "JPEG" else {}))


class OffscreenStudio:
    """Stills and videos of ``left`` (and ``right``, side by side) at ``size`` (width, height) pixels.

    ``levels`` is the surface's subdivision level, ``samples`` the MSAA sample count (0 for none; clamped to
    what the GPU offers); ``separate_cameras`` gives the right face a camera of its own, framing it alone (a
    character in its own units and size). Use it as a context manager, or call :meth:`release`, to free the
    context.
    """

    def __init__(
        self,
        size: tuple[int, int] = (1280, 720),
        left: FaceModel | None = None,
        right: FaceModel | None = None,
        levels: int = 3,
        samples: int = 4,
        *,
        layout: FaceLayout | None = None,
        background: Sequence[float] = DEFAULT_BACKGROUND,
        ctx: moderngl.Context | None = None,
        separate_cameras: bool = False,
    ) -> None:
        if left is None:
            raise TypeError("OffscreenStudio needs a face model: OffscreenStudio(size, left=model)")
        width, height = (int(v) for v in size)
        if width < 2 or height < 2:
            raise ValueError(f"size must be at least 2 x 2 pixels, got {size}")
        self.size = (width, height)
        self._own_ctx = ctx is None
        self.ctx = ctx or create_context()
        self.use()
        self.samples = int(min(max(samples, 0), self.ctx.max_samples))
        ctx = self.ctx
        self._resolved = ctx.framebuffer(
            color_attachments=[ctx.renderbuffer(self.size, 4)],
            depth_attachment=ctx.depth_renderbuffer(self.size) if self.samples == 0 else None,
        )
        if self.samples:
            # a multisampled texture, resolved by a shader: on llvmpipe several times faster than a blit
            self._msaa_tex = ctx.texture(self.size, 4, samples=self.samples)
            self._msaa = ctx.framebuffer(
                color_attachments=[self._msaa_tex],
                depth_attachment=ctx.depth_renderbuffer(self.size, samples=self.samples),
            )
            self._resolve = ctx.program(
                vertex_shader=shader_source("resolve.vert.glsl"),
                fragment_shader=shader_source("resolve.frag.glsl"),
            )
            self._resolve["u_samples"].value = self.samples
            self._resolve_vao = ctx.vertex_array(self._resolve, [])
        else:
            self._msaa = self._msaa_tex = self._resolve = self._resolve_vao = None
        self.left = FaceRenderer(ctx, left, layout=layout, levels=levels)
        self.right = FaceRenderer(ctx, right, layout=layout, levels=levels) if right is not None else None
        right_camera = Camera(yaw=10.0, pitch=4.0) if separate_cameras and self.right is not None else None
        self.studio = Studio(ctx, self.left, self.right, right_camera=right_camera, background=background)
        self.studio.frame(width, height)

    def use(self) -> None:
        """Make this studio's context current (several studios may live in one process); it stays current."""
        self.ctx.__enter__()

    @property
    def cameras(self) -> list[Camera]:
        """The camera of each side (shared by default)."""
        return self.studio.cameras

    def viewports(self) -> list[tuple[int, int, int, int]]:
        """The (x, y, w, h) GL viewport of each side."""
        return self.studio.viewports(*self.size)

    def render(
        self,
        coeffs: np.ndarray | Sequence[float] | None = None,
        mode: str = "surface",
        markers: bool = False,
        right_coeffs: np.ndarray | Sequence[float] | None = None,
        poses: Sequence[np.ndarray | None] | None = None,
    ) -> np.ndarray:
        """One frame for ``coeffs`` (k,) in sigma (None: the mean face) as an (H, W, 3) uint8 image, top row
        first; ``right_coeffs`` and ``poses`` as :meth:`puppet.render.gl.Studio.draw` takes them."""
        if mode not in MODES:
            raise ValueError(f"unknown draw mode {mode!r}: use one of {', '.join(MODES)}")
        self.draw(coeffs, mode, markers, right_coeffs, poses)
        data = self._resolved.read(components=3, alignment=1)
        w, h = self.size
        return np.frombuffer(data, dtype=np.uint8).reshape(h, w, 3)[::-1].copy()

    def finish(self) -> None:
        """Wait for the GPU to finish every command sent (for honest timings)."""
        self.use()
        self.ctx.finish()

    def draw(
        self,
        coeffs: np.ndarray | Sequence[float] | None = None,
        mode: str = "surface",
        markers: bool = False,
        right_coeffs: np.ndarray | Sequence[float] | None = None,
        poses: Sequence[np.ndarray | None] | None = None,
    ) -> None:
        """Draw a frame into the framebuffer without reading it back (for benchmarks, with :meth:`finish`)."""
        self.use()
        per_side = self.studio.side_coefficients(coeffs, right_coeffs)
        for renderer, c in zip(self.studio.renderers, per_side, strict=True):  # blend first: no mid-frame flush
            renderer.prepare(c, mode, markers)
        target = self._msaa or self._resolved
        target.use()
        # with MSAA the backdrop is painted by the resolve pass, once a pixel instead of once a sample
        self.studio.draw(
            coeffs, *self.size, mode=mode, markers=markers, background=self._msaa is None,
            right_coeffs=right_coeffs, poses=poses,
        )  # fmt: skip
        if self._msaa is not None:
            self._resolve_pass()

    def _resolve_pass(self) -> None:
        """Average the samples into the read-back framebuffer, painting the backdrop where faces do not cover."""
        ctx, prog = self.ctx, self._resolve
        top, bottom = self.studio.background_colors()
        prog["u_top"].value = top
        prog["u_bottom"].value = bottom
        views = self.studio.viewports(*self.size)
        vps = np.zeros((2, 4), np.float32)
        vps[: len(views)] = views
        prog["u_viewports"].write(vps.tobytes())
        prog["u_n_viewports"].value = len(views)
        prog["u_image"].value = 0
        self._resolved.use()
        ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
        self._msaa_tex.use(0)
        self._resolve_vao.render(moderngl.TRIANGLES, vertices=3)

    def save_png(
        self,
        path: str | Path,
        coeffs: np.ndarray | Sequence[float] | None = None,
        mode: str = "surface",
        markers: bool = False,
    ) -> Path:
        """Render one frame and write it as the image its extension names (PNG, or JPEG for ``.jpg``/``.jpeg``;
        anything else as PNG); returns the path."""
        path = Path(path)
        save_image(path, self.render(coeffs, mode, markers))
        return path

    def release(self) -> None:
        """Free the renderers, the framebuffers and the context (when this studio made it)."""
        if self.ctx is None:
            return
        self.use()
        for r in (self.left, self.right):
            if r is not None:
                r.release()
        self.studio.release()
        for obj in (self._resolve_vao, self._resolve):
            if obj is not None:
                obj.release()
        for fbo in (self._msaa, self._resolved):
            if fbo is not None:
                for att in (*fbo.color_attachments, fbo.depth_attachment):
                    if att is not None:
                        att.release()
                fbo.release()
        if self._own_ctx:
            self.ctx.release()
        self.ctx = None  # type: ignore[assignment]

    def __enter__(self) -> OffscreenStudio:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
