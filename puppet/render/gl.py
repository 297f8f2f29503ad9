"""The face on the GPU (OpenGL 3.3 core through moderngl): one upload of the basis, k numbers a frame.

A :class:`FaceRenderer` stores the run-time basis ``s_i e_i`` and the mean once, in an RGB32F texture addressed
with ``texelFetch`` (rows wrap, since GL 3.3 has no storage buffers): per surface vertex ``3 (k + 1)`` texels
(position, tangent u, tangent v for each component, then the mean) and per marker ``k + 1`` texels. Each frame
sends only the k coefficients, as a uniform array. A blend pass, a vertex shader run once per vertex over
``gl_VertexID`` and captured by transform feedback into a vertex buffer, computes ``f + sum_i c_i s_i e_i`` and
blends the two tangents the same way, so its normal ``t_u x t_v`` is the exact normal of the deformed surface
(see :func:`puppet.render.mesh.tangent_operators`); the draw then reads that buffer. The same buffer, read back,
is :meth:`FaceRenderer.gpu_reconstruct`, which tests hold to ``FaceModel.reconstruct``.

Draw modes: ``"wire"`` is the paper's Figure 3 (links as anti-aliased screen-space lines, markers as shaded
dots, both expanded by geometry shaders since core profiles have no wide lines), ``"surface"`` is the lit skin
(Lambert with a little Blinn-Phong: a warm key, a cool fill, a rim and a sky/ground ambient) with eyes, brows
and lips painted in a texture over the rest face, and ``markers=True`` overlays the wireframe on the surface.

A rig face (the shipped ICT-FaceKit head, :mod:`puppet.render.rig`) also carries a material per vertex
(:func:`puppet.render.paint.rig_materials`): the face part samples the painted map (skin, lips, brows), or,
when the model has its own colours (``FaceModel.albedo``: the fox's fur), its skin wears those; the other parts
their own albedo, and the shader draws the iris and pupil, the clear cornea and the lash strands as
patterns. Its triangles are drawn in layers: the opaque ones, then the cornea and the lashes blended over them
(premultiplied "over", depth writes off); the kit's transparent helper layers are left out.

The GLSL is in ``shaders/`` (:mod:`puppet.render.shader_source`), the camera in :mod:`puppet.render.camera` and
the painted albedo in :mod:`puppet.render.paint`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import moderngl
import numpy as np

from puppet.capture.layout import FaceLayout
from puppet.face.model import FaceModel
from puppet.render.camera import Camera
from puppet.render.mesh import FaceMesh
from puppet.render.paint import cached_paint_map, paint_map, rig_materials
from puppet.render.rig import unit_mm
from puppet.render.shader_source import shader_source, with_defines

__all__ = ["DEFAULT_BACKGROUND", "MAX_COMPONENTS", "MODES", "FaceRenderer", "Studio", "gl_flush", "software_gl"]

MAX_COMPONENTS = 64
"""Most coefficients a renderer takes (the size of the shader's uniform array)."""

MODES = ("surface", "wire")
"""The draw modes."""

DEFAULT_BACKGROUND = (0.22, 0.24, 0.28)
"""A cool slate grey (sRGB): the middle of the background gradient."""

# colours of the markers by region (sRGB), and of the links
_REGION_COLORS: dict[str, tuple[float, float, float]] = {
    "upper_lip": (0.95, 0.36, 0.36),
    "lower_lip": (0.95, 0.36, 0.36),
    "mouth_corners": (0.98, 0.55, 0.30),
    "jaw": (0.98, 0.74, 0.28),
    "cheeks": (0.55, 0.85, 0.50),
    "brows": (0.40, 0.80, 0.95),
    "eyes": (0.70, 0.62, 0.98),
    "nose": (0.95, 0.90, 0.55),
    "forehead": (0.60, 0.75, 0.98),
}
_MARKER_COLOR = (0.92, 0.92, 0.92)
_LINK_COLOR = (0.78, 0.84, 0.95)


def _activate(ctx: moderngl.Context) -> None:
    """Make ``ctx`` current (it stays current): several contexts may live in one process, e.g. two studios."""
    ctx.__enter__()


def _mat(m: np.ndarray) -> bytes:
    """A numpy (4, 4) matrix as the column-major float32 bytes GLSL expects."""
    return np.ascontiguousarray(m.T, dtype=np.float32).tobytes()


# ------------------------------------------------------------------------------------------------------ renderer
def software_gl(ctx: moderngl.Context) -> bool:
    """Whether ``ctx`` renders on the CPU (Mesa's llvmpipe or softpipe, SwiftShader), where what the vertex stage
    does is dear and the studio draws its rig faces at their level of detail."""
    name = str(ctx.info.get("GL_RENDERER", "")).lower()
    return any(word in name for word in ("llvmpipe", "softpipe", "swiftshader"))


@functools.cache
def _gl_flush_function():
    """The GL library's ``glFlush`` (glvnd dispatches it to the current context), or None where none is found."""
    import ctypes
    import ctypes.util

    for name in ("libGL.so.1", "libOpenGL.so.0", ctypes.util.find_library("GL")):
        if not name:
            continue
        try:
            fn = ctypes.CDLL(name).glFlush
        except (OSError, AttributeError):
            continue
        fn.restype, fn.argtypes = None, []
        return fn
    return None


def gl_flush() -> bool:
    """Hand the GL commands issued so far to the driver without waiting for them (``glFlush``), so that a
    software rasteriser draws them on its own threads while Python goes on with the frame; False where no GL
    library was found to call (moderngl 5 has no flush of its own)."""
    fn = _gl_flush_function()
    if fn is None:
        return False
    fn()
    return True


class FaceRenderer:
    """One face model on the GPU: its basis uploaded once, drawn as a lit surface or the marker wireframe.

    Each frame runs two passes: a blend pass, where a vertex shader computes every vertex (and its normal) from
    ``gl_VertexID``, the basis texture and the coefficient uniforms and transform feedback stores the result in
    a vertex buffer, exactly once per vertex; then the draw, which reads that buffer like any mesh. (Blending in
    the drawing shader instead makes software rasterisers re-blend shared vertices of indexed triangles several
    times over.) ``levels`` is the Loop subdivision level of the surface (3: 1,880 vertices for the default
    face; see :mod:`puppet.render.mesh`); ``cpu_blend`` blends the surface in numpy instead (None: where the
    GL is a software rasteriser, see :func:`software_gl`); ``lod`` draws a rig face at its rig's level of detail
    (a third of the triangles, :mod:`puppet.render.lod`), as the studio window does there; ``vertex_light``
    (default: with ``lod``) lights the plain surface at its vertices and only finishes each pixel (the eyes and
    lashes stay lit per pixel), which a software rasteriser's pixels pay for most. Each method makes ``ctx``
    current first.
    """

    def __init__(
        self,
        ctx: moderngl.Context,
        model: FaceModel,
        layout: FaceLayout | None = None,
        levels: int = 3,
        lod: bool = False,
        cpu_blend: bool | None = None,
        vertex_light: bool | None = None,
    ) -> None:
        self.ctx = ctx
        _activate(ctx)
        self._layout = layout
        self._levels = int(levels)
        self._lod = bool(lod)
        if cpu_blend is None:
            cpu_blend = software_gl(ctx)
        self.cpu_blend = bool(cpu_blend)
        """Whether the surface is blended in numpy and uploaded (the default on a software rasteriser, whose
        single-threaded vertex stage blends 22,000 rig vertices 10x slower than one matrix product) rather than
        in the blend pass on the GPU."""
        self._objects: list = []
        self._max_tex = int(ctx.info.get("GL_MAX_TEXTURE_SIZE", 8192))
        self._coeffs = np.zeros(MAX_COMPONENTS, dtype=np.float32)
        self._blended: dict[str, bytes | None] = {"surface": None, "wire": None}
        self.drawn_box: tuple[np.ndarray, np.ndarray] | None = None
        """(lo, hi) model-space corners of the box around the surface vertices of the last numpy blend (None
        until one, or where the blend runs on the GPU): where on screen the head can be, for the studio."""
        self._paint_tex: moderngl.Texture | None = None
        self._rig = None
        self._detail_progs: dict[int, moderngl.Program] = {}
        self.cull_back_faces = True
        """Whether the parts whose winding is known (a rig's) are drawn without their back faces: the same image,
        fewer triangles to rasterise (False only to measure what culling saves)."""
        self._blend_surface = ctx.program(
            vertex_shader=shader_source("blend_surface.vert.glsl"), varyings=["v_world", "v_normal"]
        )
        self._blend_wire = ctx.program(vertex_shader=shader_source("blend_wire.vert.glsl"), varyings=["v_world"])
        self.vertex_light = self._lod if vertex_light is None else bool(vertex_light)
        light = {"VERTEX_LIGHT": 1} if self.vertex_light else {}
        self._surface_prog = ctx.program(
            vertex_shader=with_defines(shader_source("surface.vert.glsl"), **light),
            fragment_shader=with_defines(shader_source("surface.frag.glsl"), **light),
        )
        self._line_prog = ctx.program(
            vertex_shader=shader_source("wire.vert.glsl"),
            geometry_shader=shader_source("line.geom.glsl"),
            fragment_shader=shader_source("line.frag.glsl"),
        )
        self._point_prog = ctx.program(
            vertex_shader=shader_source("wire.vert.glsl"),
            geometry_shader=shader_source("point.geom.glsl"),
            fragment_shader=shader_source("point.frag.glsl"),
        )
        self._programs = [
            self._blend_surface,
            self._blend_wire,
            self._surface_prog,
            self._line_prog,
            self._point_prog,
        ]
        self._tf_rb = ctx.renderbuffer((1, 1), 4)
        self._tf_fbo = ctx.framebuffer(color_attachments=[self._tf_rb])
        self._build(model, cache=True)
        lo, hi = self.mesh.bounds()
        self.camera = Camera.framing(lo, hi, aspect=0.9)

    # -------------------------------------------------------------------------------------------- resources
    def _release_objects(self) -> None:
        for obj in self._objects:
            obj.release()
        self._objects = []

    def _texture(self, texels: np.ndarray) -> tuple[moderngl.Texture, int]:
        """An RGB32F texture holding ``texels`` (N, 3) in rows of up to the largest width the GPU allows."""
        n = max(len(texels), 1)
        width = min(n, self._max_tex)
        height = -(-n // width)
        if height > self._max_tex:
            raise ValueError(
                f"face too large for one texture: {n} texels over {self._max_tex}^2; lower the subdivision level"
            )
        data = np.zeros((width * height, 3), dtype=np.float32)
        data[: len(texels)] = texels
        tex = self.ctx.texture((width, height), 3, data.tobytes(), dtype="f4")
        tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        tex.repeat_x = tex.repeat_y = False
        self._objects.append(tex)
        return tex, width

    def _buffer(self, data: np.ndarray | None = None, reserve: int = 0) -> moderngl.Buffer:
        if data is not None:
            raw = np.ascontiguousarray(data).tobytes()
            buf = self.ctx.buffer(raw if raw else b"\0" * 16)
        else:
            buf = self.ctx.buffer(reserve=max(reserve, 16), dynamic=True)
        self._objects.append(buf)
        return buf

    def _surface_texels(self) -> np.ndarray:
        """Per vertex, per row (components then mean): position, tangent u, tangent v, as (N, 3) texels."""
        mesh = self.mesh
        if not len(mesh.triangles):
            return np.zeros((1, 3), np.float32)
        sb = mesh.surface_basis()  # (k+1, V, 3)
        tb = mesh.tangent_basis()  # (2, k+1, V, 3)
        block = np.stack([sb, tb[0], tb[1]], axis=2)  # (k+1, V, 3 which, 3 xyz)
        return block.transpose(1, 0, 2, 3).reshape(-1, 3)

    def _moving_runs(self, texels: np.ndarray, gap: int = 64) -> list[tuple[int, int]]:
        """The (first, count) runs of surface vertices the coefficients move (some component displaces the vertex
        or its tangents), runs less than ``gap`` apart merged: after the first blend pass only these are blended
        again (a rig's skull, most of its eyeballs and the back of its teeth stay where the mean puts them)."""
        n, k = self._n_surface, self.mesh.k
        if not n:
            return []
        block = texels[: n * 3 * (k + 1)].reshape(n, k + 1, 9)[:, :k]
        idx = np.flatnonzero(np.any(block != 0.0, axis=(1, 2)))
        if not len(idx):
            return []
        cuts = np.flatnonzero(np.diff(idx) > gap)
        starts, ends = idx[np.r_[0, cuts + 1]], idx[np.r_[cuts, len(idx) - 1]] + 1
        return [(int(a), int(b - a)) for a, b in zip(starts, ends, strict=True)]

    def _cpu_basis(self, texels: np.ndarray, triangles: np.ndarray | None = None) -> None:
        """The numpy blend's operands: the vertices the triangles draw, and per coefficient (then the mean) their
        position and tangents as one float32 row, so a frame is one ``c_aug @ basis`` product."""
        n, k = self._n_surface, self.mesh.k
        if triangles is not None:
            self._cpu_used = np.unique(np.asarray(triangles, dtype=np.int64)) if n else np.zeros(0, np.int64)
        used = self._cpu_used
        block = texels[: n * 3 * (k + 1)].reshape(n, k + 1, 9)[used]  # (U, k+1, 9)
        self._cpu_rows = np.ascontiguousarray(block.transpose(1, 0, 2).reshape(k + 1, -1), dtype=np.float32)
        self._cpu_out = np.zeros((n, 6), dtype=np.float32)
        self._cpu_drawn = np.zeros((len(used), 6), dtype=np.float32)
        self._cpu_c = np.zeros(k + 1, dtype=np.float32)
        self._cpu_c[k] = 1.0

    def _blend_cpu(self) -> None:
        """Blend the drawn surface vertices for ``self._coeffs`` in numpy and upload them with their normals."""
        k = self.mesh.k
        self._cpu_c[:k] = self._coeffs[:k]
        # einsum's own loop, not BLAS: a BLAS worker thread left spinning after the product takes a core from
        # the software rasteriser for the rest of the frame (a third of the frame rate, measured)
        flat = np.einsum("i,ij->j", self._cpu_c, self._cpu_rows)
        block = flat.reshape(-1, 9)  # per drawn vertex: position, tangent u, tangent v
        rows = self._cpu_drawn
        rows[:, :3] = block[:, :3]
        u, v = block[:, 3:6], block[:, 6:9]
        # their cross product, the normal, written in place (np.cross costs more than the blend itself here)
        for i, (a, b) in enumerate(((1, 2), (2, 0), (0, 1))):
            np.multiply(u[:, a], v[:, b], out=rows[:, 3 + i])
            rows[:, 3 + i] -= u[:, b] * v[:, a]
        out = self._cpu_out
        out[self._cpu_used] = rows
        if len(rows):  # column by column: a reduction down the (U, 6) array's first axis is ten times slower
            cols = [rows[:, i] for i in range(3)]
            self.drawn_box = (
                np.array([c.min() for c in cols], np.float64),
                np.array([c.max() for c in cols], np.float64),
            )
        # fresh storage each frame, so the upload does not wait for the rasteriser to finish the last frame
        self._surface_vbo.orphan(out.nbytes)
        self._surface_vbo.write(out)

    def _wire_texels(self) -> np.ndarray:
        return self.mesh.wire_basis().transpose(1, 0, 2).reshape(-1, 3)  # (M (k+1), 3)

    def _build(self, model: FaceModel, cache: bool = False) -> None:
        """(Re)make the mesh and every per-face GPU object for ``model`` (with ``cache``, its tangent frames and
        painted map kept on disk for the next session: the faces a renderer opens on, not each edit)."""
        if model.k > MAX_COMPONENTS:
            raise ValueError(f"the renderer takes up to {MAX_COMPONENTS} components; this model has {model.k}")
        self._release_objects()
        self.model = model
        self.mesh = FaceMesh.from_model(model, self._layout, self._levels, lod=self._lod, cache=cache)
        mesh = self.mesh
        ctx = self.ctx
        surface_texels = self._surface_texels()
        self._surface_tex, self._surface_width = self._texture(surface_texels)
        self._wire_tex, self._wire_width = self._texture(self._wire_texels())
        n_surf = mesh.n_vertices if len(mesh.triangles) else 0
        self._surface_vbo = self._buffer(reserve=max(n_surf, 1) * 24)
        self._wire_vbo = self._buffer(reserve=mesh.n_wire * 12)
        material, detail, triangles, self._batches = self._materials()
        self._paint_buf = self._buffer(self._paint())
        material_buf = self._buffer(material)
        detail_buf = self._buffer(detail)
        colors = np.tile(np.array(_MARKER_COLOR, np.float32), (mesh.n_wire, 1))
        for region in mesh.layout.regions:
            if region in _REGION_COLORS:
                colors[mesh.region(region)] = _REGION_COLORS[region]
        colors_buf = self._buffer(colors)
        link_colors_buf = self._buffer(np.tile(np.array(_LINK_COLOR, np.float32), (mesh.n_wire, 1)))
        tri_buf = self._buffer(triangles.astype(np.int32))
        link_buf = self._buffer(mesh.links.astype(np.int32))
        self._blend_surface_vao = ctx.vertex_array(self._blend_surface, [])
        self._blend_wire_vao = ctx.vertex_array(self._blend_wire, [])
        attributes = [
            (self._surface_vbo, "3f 3f", "in_pos", "in_normal"),
            (self._paint_buf, "4f", "in_paint"),
            (material_buf, "4f", "in_material"),
            (detail_buf, "4f", "in_detail"),
        ]
        self._surface_vaos = {}
        for code in sorted({batch[4] for batch in self._batches} | {0}):
            prog = self._surface_program(code)
            used = [a for a in attributes if all(prog.get(name, None) is not None for name in a[2:])]
            self._surface_vaos[code] = ctx.vertex_array(prog, used, index_buffer=tri_buf, index_element_size=4)
        self._surface_vao = self._surface_vaos[0]
        self._line_vao = ctx.vertex_array(
            self._line_prog,
            [(self._wire_vbo, "3f", "in_pos"), (link_colors_buf, "3f", "in_color")],
            index_buffer=link_buf,
            index_element_size=4,
        )
        self._point_vao = ctx.vertex_array(
            self._point_prog, [(self._wire_vbo, "3f", "in_pos"), (colors_buf, "3f", "in_color")]
        )
        self._objects += [
            self._blend_surface_vao,
            self._blend_wire_vao,
            *self._surface_vaos.values(),
            self._line_vao,
            self._point_vao,
        ]
        self._n_surface = n_surf
        self._surface_runs = self._moving_runs(surface_texels)
        self._cpu_basis(surface_texels, triangles)
        self._n_tri_indices = int(triangles.size)
        self._n_link_indices = int(mesh.links.size)
        # an overlay sits this far in front of the surface: the most a marker lies under the subdivided skin
        gap = np.linalg.norm(mesh.S[: mesh.n_markers] @ mesh.mean - mesh.mean, axis=1).max() if n_surf else 0.0
        self._overlay_bias = float(gap) + 2.0 / unit_mm(mesh.units)
        self._blended = {"surface": None, "wire": None}
        self.drawn_box = None
        self._paint_uniforms(cache=cache)

    def _paint(self) -> np.ndarray:
        """Static per-vertex data: the rest-face position the painted eyes, brows and lips are drawn in, and how
        much the painted map applies there (everywhere but on a rig's parts other than its face)."""
        rest = self.mesh.S @ self.mesh.mean
        if self._rig is not None:
            painted = self._rig.painted
        else:  # a mesh face with its own colours wears them; any other face the painted map
            painted = np.full(len(rest), 0.0 if self._own_colours() else 1.0)
        return np.c_[rest, painted].astype(np.float32)

    def _surface_program(self, detail: int) -> moderngl.Program:
        """The surface program that draws pattern ``detail`` (:data:`puppet.render.paint.DETAILS`; 0 the plain
        surface): one variant of the surface shader each, made when a face first needs it."""
        if detail == 0:
            return self._surface_prog
        if detail not in self._detail_progs:
            frag = with_defines(shader_source("surface.frag.glsl"), DETAIL=detail)
            self._detail_progs[detail] = self.ctx.program(
                vertex_shader=shader_source("surface.vert.glsl"), fragment_shader=frag
            )
        return self._detail_progs[detail]

    def _materials(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple[int, int, bool, bool, int]]]:
        """Per vertex, the material (linear albedo, specular) and the pattern the surface shader draws, then the
        triangles in draw order and their batches ``(first, count, cull, blended, detail)``: for a rig face from
        its parts (:meth:`puppet.render.paint.RigMaterials.order`), for any other the painted map alone, every
        triangle plain, opaque and two-sided (a marker face's winding is not known)."""
        mesh = self.mesh
        has_rig = mesh.rig is not None and len(mesh.triangles)
        self._rig = rig_materials(mesh, self.model.albedo) if has_rig else None
        if self._rig is None:
            n = max(mesh.n_vertices, 1)
            batches = [(0, len(mesh.triangles), False, False, 0)] if len(mesh.triangles) else []
            material = np.ones((n, 4), np.float32)
            if self._own_colours():  # linear albedo from the face's sRGB colours, a little specular
                material[: mesh.n_vertices, :3] = (np.asarray(self.model.albedo, np.float32) / 255.0) ** 2.2
                material[:, 3] = 0.4
            return material, np.zeros((n, 4), np.float32), mesh.triangles, batches
        triangles, batches = self._rig.order(mesh.triangles)
        return self._rig.material, self._rig.detail, triangles, batches

    def _own_colours(self) -> bool:
        """Whether a face that is not a rig's draws its own per-vertex colours (``FaceModel.albedo``: a
        character's material colours) instead of the painted map."""
        albedo = self.model.albedo
        return self._rig is None and albedo is not None and len(albedo) == self.mesh.n_vertices

    def _paint_uniforms(self, cache: bool = False) -> None:
        """(Re)draw the albedo map of the painted eyes, brows and lips and point the surface shader at it (with
        ``cache``, the map of a rig face is kept on disk for the next session: a face the studio opens on)."""
        skin = self.model.metadata.get("skin")
        rgba, box = cached_paint_map(self.mesh, skin=skin) if cache else paint_map(self.mesh, skin=skin)
        if self._paint_tex is not None:
            self._paint_tex.release()
        linear = (np.asarray(rgba, dtype=np.float32) / 255.0) ** np.array([2.2, 2.2, 2.2, 1.0], dtype=np.float32)
        tex = self.ctx.texture(
            (rgba.shape[1], rgba.shape[0]), 4, np.ascontiguousarray(linear, dtype="f2").tobytes(), dtype="f2"
        )
        tex.repeat_x = tex.repeat_y = False
        tex.build_mipmaps()
        tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        self._paint_tex = tex
        self._paint_box = tuple(float(b) for b in box)
        for prog in self._surface_programs():
            prog["u_paint_box"].value = self._paint_box

    def _surface_programs(self) -> list[moderngl.Program]:
        """The surface programs this face draws with (the plain one and the variants its batches need)."""
        return [self._surface_prog, *self._detail_progs.values()]

    # -------------------------------------------------------------------------------------------- per frame
    def update_face(self, model: FaceModel) -> None:
        """Take an edited model: the same markers re-upload the bases in place, new markers rebuild the mesh."""
        _activate(self.ctx)
        mesh_face = (model.metadata or {}).get("kind") == "mesh" or self.mesh.is_mesh_face
        if list(model.names) == self.mesh.names and model.k == self.mesh.k and not mesh_face:
            self.model = model
            self.mesh.set_model(model)
            if self._n_surface:
                texels = self._surface_texels()
                self._write_texels(self._surface_tex, texels)
                self._surface_runs = self._moving_runs(texels)
                self._cpu_basis(texels)
            self._write_texels(self._wire_tex, self._wire_texels())
            self._paint_buf.write(self._paint().tobytes())
            self._blended = {"surface": None, "wire": None}
            self._paint_uniforms()
        else:
            self._build(model)

    @staticmethod
    def _write_texels(tex: moderngl.Texture, texels: np.ndarray) -> None:
        data = np.zeros((tex.width * tex.height, 3), dtype=np.float32)
        data[: len(texels)] = texels
        tex.write(data.tobytes())

    def _blend(self, coeffs: np.ndarray | Sequence[float] | None, what: str) -> None:
        """Run the blend pass for ``what`` ("surface" or "wire") into its vertex buffer, unless it already
        holds these coefficients."""
        self._coeffs[:] = 0.0
        if coeffs is not None:
            c = np.asarray(coeffs, dtype=np.float32).ravel()[: self.mesh.k]
            self._coeffs[: len(c)] = c
        key = self._coeffs.tobytes()
        if self._blended[what] == key:
            return
        runs = [(0, self._n_surface if what == "surface" else self.mesh.n_wire)]
        if what == "surface" and self._blended[what] is not None:  # the still vertices hold from the last pass
            runs = self._surface_runs
        if what == "surface" and self.cpu_blend and self._n_surface:
            self._blend_cpu()
            self._blended[what] = key
            return
        if what == "surface":
            prog, vao, vbo, n = self._blend_surface, self._blend_surface_vao, self._surface_vbo, self._n_surface
            tex, width = self._surface_tex, self._surface_width
        else:
            prog, vao, vbo, n = self._blend_wire, self._blend_wire_vao, self._wire_vbo, self.mesh.n_wire
            tex, width = self._wire_tex, self._wire_width
        if n:
            tex.use(0)
            prog["u_basis"].value = 0
            prog["u_width"].value = width
            prog["u_k"].value = self.mesh.k
            prog["u_coeffs"].write(key)
            # a draw needs a complete framebuffer even with rasterisation off, and a headless context's
            # default one is not: bind a 1 x 1 one for the pass, then give the caller's back
            previous = self.ctx.fbo
            self._tf_fbo.use()
            for first, count in runs:
                vao.transform(vbo, mode=moderngl.POINTS, vertices=count, first=first, buffer_offset=24 * first)
            if previous is not None and previous is not self._tf_fbo:
                previous.use()
        self._blended[what] = key

    def prepare(
        self, coeffs: np.ndarray | Sequence[float] | None, mode: str = "surface", markers: bool = False
    ) -> None:
        """Run the blend passes a draw of ``coeffs`` needs (a no-op when they already hold these coefficients).

        :meth:`draw` calls it, but calling it before binding and clearing the target saves a software
        rasteriser from flushing a half-drawn frame to run the blend, which is dear with multisampling.
        """
        _activate(self.ctx)
        surface = mode == "surface" and self._n_surface > 0
        if surface:
            self._blend(coeffs, "surface")
        if not surface or markers:
            self._blend(coeffs, "wire")

    def draw(
        self,
        coeffs: np.ndarray | Sequence[float] | None,
        viewport: Sequence[int],
        camera: Camera | None = None,
        mode: str = "surface",
        markers: bool = False,
        pose: np.ndarray | None = None,
    ) -> None:
        """Draw the face for ``coeffs`` (k,) into ``viewport`` (x, y, w, h) of the bound framebuffer.

        ``mode`` is ``"surface"`` or ``"wire"``; ``markers`` overlays the wireframe on the surface. Missing
        coefficients are zero and extra ones ignored. ``pose`` is a (4, 4) model matrix placing the face in the
        world (a character's head turned about its neck), folded into the view matrix; it must be rigid, since
        the normals go through the same matrix. The caller clears; depth test and blending are set here.
        """
        if mode not in MODES:
            raise ValueError(f"unknown draw mode {mode!r}: use one of {', '.join(MODES)}")
        cam = camera or self.camera
        ctx = self.ctx
        _activate(ctx)
        x, y, w, h = (int(v) for v in viewport)
        view_m = cam.view() if pose is None else cam.view() @ np.asarray(pose, dtype=np.float64).reshape(4, 4)
        view, proj = _mat(view_m), _mat(cam.projection(w / max(h, 1)))
        surface = mode == "surface" and self._n_surface > 0
        self.prepare(coeffs, mode, markers)
        ctx.viewport = (x, y, w, h)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE)
        if surface:
            ctx.disable(moderngl.BLEND)
            self._paint_tex.use(1)
            for prog in self._surface_programs():
                prog["u_paint"].value = 1
                prog["u_view"].write(view)
                prog["u_proj"].write(proj)
            if self.vertex_light:
                self._surface_prog["u_paint_lod"].value = self._paint_lod(cam, h)
            self._draw_batches()
        if not surface or markers:
            self._draw_wire((w, h), view, proj, overlay=surface)

    def _paint_lod(self, cam: Camera, height: int) -> float:
        """The painted map's mip level for a face seen by ``cam`` in a viewport ``height`` pixels tall: the
        whole number nearest log2 of the map's texels to a pixel at the camera's distance. One level for the
        face, set per frame, instead of one per pixel from its derivatives: a software rasteriser then fetches
        one level, not two (the face is seen nearly square on; its sides get a little less filtering)."""
        tex_w = max(int(self._paint_tex.size[0]), 1)
        texel = self._paint_box[2] / tex_w
        pixel = 2.0 * cam.distance * math.tan(math.radians(cam.fov) / 2.0) / max(int(height), 1)
        if texel <= 0 or pixel <= 0:
            return 0.0
        levels = int(math.log2(tex_w))
        return float(min(max(round(math.log2(pixel / texel)), 0), levels))

    @property
    def n_triangles(self) -> int:
        """Triangles the surface draws (a rig's hidden helper layers left out)."""
        return self._n_tri_indices // 3

    def _draw_batches(self) -> None:
        """Draw the surface's batches in order: opaque ones, back faces culled where the winding is known, then
        the blended ones (a rig's cornea and lashes), premultiplied "over" with depth tested but not written."""
        ctx = self.ctx
        fbo = ctx.fbo
        try:
            for first, count, cull, blended, detail in self._batches:
                if cull and self.cull_back_faces:
                    ctx.enable(moderngl.CULL_FACE)
                else:
                    ctx.disable(moderngl.CULL_FACE)
                if blended:
                    ctx.enable(moderngl.BLEND)
                    ctx.blend_func = (
                        moderngl.ONE,
                        moderngl.ONE_MINUS_SRC_ALPHA,
                        moderngl.ONE,
                        moderngl.ONE_MINUS_SRC_ALPHA,
                    )
                    fbo.depth_mask = False
                self._surface_vaos[detail].render(moderngl.TRIANGLES, vertices=3 * count, first=3 * first)
        finally:
            fbo.depth_mask = True
            ctx.disable(moderngl.BLEND | moderngl.CULL_FACE)

    def _draw_wire(self, size: tuple[int, int], view: bytes, proj: bytes, overlay: bool) -> None:
        ctx = self.ctx
        ctx.enable(moderngl.BLEND)
        # "over" for colour and for alpha, so a transparent target ends up premultiplied (see Studio.draw)
        ctx.blend_func = (
            moderngl.SRC_ALPHA,
            moderngl.ONE_MINUS_SRC_ALPHA,
            moderngl.ONE,
            moderngl.ONE_MINUS_SRC_ALPHA,
        )
        scale = size[1] / 720.0
        bias = self._overlay_bias if overlay else 0.0
        for prog, width, extra in (
            (self._line_prog, max(1.2, (1.6 if overlay else 2.4) * scale), 4.0 if overlay else 0.0),
            (self._point_prog, max(3.0, (7.0 if overlay else 10.0) * scale), 1.0),
        ):
            prog["u_view"].write(view)
            prog["u_proj"].write(proj)
            prog["u_bias"].value = bias + extra
            prog["u_viewport"].value = (float(size[0]), float(size[1]))
            prog["u_size"].value = float(width)
        self._line_prog["u_tint"].value = (1.0, 1.0, 1.0, 0.55) if overlay else (1.0, 1.0, 1.0, 0.9)
        if self._n_link_indices:
            self._line_vao.render(moderngl.LINES, vertices=self._n_link_indices)
        if self.mesh.n_wire:
            self._point_vao.render(moderngl.POINTS, vertices=self.mesh.n_wire)
        ctx.disable(moderngl.BLEND)

    # -------------------------------------------------------------------------------------------- read-back
    def gpu_reconstruct(self, coeffs: np.ndarray | Sequence[float]) -> np.ndarray:
        """(M, 3) markers for ``coeffs`` as the GPU blends them for drawing: the blend pass's transform-feedback
        buffer read back (model marker order; a mesh face's bound vertices). It must equal
        ``FaceModel.reconstruct``."""
        _activate(self.ctx)
        self._blend(coeffs, "wire")
        n = self.mesh.n_wire
        return np.frombuffer(self._wire_vbo.read(size=n * 12), dtype=np.float32).reshape(n, 3).copy()

    def gpu_surface(self, coeffs: np.ndarray | Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """(V_sub, 3) surface positions and unit normals for ``coeffs``, read back from the blend pass."""
        _activate(self.ctx)
        self._blend(coeffs, "surface")
        n = self._n_surface
        out = np.frombuffer(self._surface_vbo.read(size=n * 24), dtype=np.float32)
        out = out.reshape(n, 2, 3).astype(np.float64)
        normals = out[:, 1]
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
        return out[:, 0], normals

    def release(self) -> None:
        """Free the GPU objects."""
        _activate(self.ctx)
        self._release_objects()
        if self._paint_tex is not None:
            self._paint_tex.release()
            self._paint_tex = None
        for prog in [*self._programs, *self._detail_progs.values()]:
            prog.release()
        self._programs = []
        self._detail_progs = {}
        self._tf_fbo.release()
        self._tf_rb.release()


# ------------------------------------------------------------------------------------------------------ studio
class Studio:
    """Two faces side by side (left and right halves) with the same coefficients, or one face when ``right`` is
    None: the original and an edit, two models, or one model at two levels.

    Each side has a camera (``cameras``); by default the right side shares the left one, so orbiting turns both,
    and it frames both faces together. A ``right_camera`` of its own frames the right face alone (a character in
    its own units and size), as the left camera then frames the left one.
    """

    def __init__(
        self,
        ctx: moderngl.Context,
        left: FaceRenderer,
        right: FaceRenderer | None = None,
        camera: Camera | None = None,
        right_camera: Camera | None = None,
        background: Sequence[float] = DEFAULT_BACKGROUND,
        aspect: float | None = None,
    ) -> None:
        self.ctx = ctx
        self.left, self.right = left, right
        self.background = tuple(float(v) for v in background)
        if camera is None:
            lo, hi = left.mesh.bounds()
            if right is not None and right_camera is None:
                rlo, rhi = right.mesh.bounds()
                lo, hi = np.minimum(lo, rlo), np.maximum(hi, rhi)
            camera = Camera.framing(lo, hi, aspect=aspect or (0.89 if right is not None else 1.78))
        self.camera = camera
        self.right_camera = right_camera
        self._bg = ctx.program(
            vertex_shader=shader_source("background.vert.glsl"),
            fragment_shader=shader_source("background.frag.glsl"),
        )
        self._bg_vao = ctx.vertex_array(self._bg, [])

    @property
    def renderers(self) -> list[FaceRenderer]:
        """The faces drawn, left to right."""
        return [r for r in (self.left, self.right) if r is not None]

    @property
    def cameras(self) -> list[Camera]:
        """The camera of each side, left to right (the same object twice when shared)."""
        cams = [self.camera]
        if self.right is not None:
            cams.append(self.right_camera or self.camera)
        return cams

    def viewports(self, width: int, height: int) -> list[tuple[int, int, int, int]]:
        """The (x, y, w, h) viewport of each side, in GL coordinates (y from the bottom)."""
        if self.right is None:
            return [(0, 0, width, height)]
        half = width // 2
        return [(0, 0, half, height), (half, 0, width - half, height)]

    def frame(self, width: int, height: int) -> None:
        """Re-fit the cameras to a framebuffer of this size (the faces centred and filling their halves; with a
        ``right_camera`` of its own, each camera its own face)."""
        vp = self.viewports(width, height)[0]
        aspect = vp[2] / max(vp[3], 1)
        if self.right is not None and self.right_camera is not None and self.right_camera is not self.camera:
            for renderer, cam in zip(self.renderers, self.cameras, strict=True):
                cam.frame(*renderer.mesh.bounds(), aspect)
            return
        lo = np.min([r.mesh.bounds()[0] for r in self.renderers], axis=0)
        hi = np.max([r.mesh.bounds()[1] for r in self.renderers], axis=0)
        for cam in {id(c): c for c in self.cameras}.values():
            cam.frame(lo, hi, aspect)

    def background_colors(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The backdrop's top and bottom colours (sRGB), from ``background``, its middle."""
        base = np.array(self.background)
        top = np.clip(base * 1.35 + 0.02, 0, 1)
        bottom = np.clip(base * 0.55, 0, 1)
        return tuple(float(v) for v in top), tuple(float(v) for v in bottom)

    def draw(
        self,
        coeffs: np.ndarray | Sequence[float] | None,
        width: int,
        height: int,
        mode: str = "surface",
        markers: bool = False,
        background: bool = True,
        right_coeffs: np.ndarray | Sequence[float] | None = None,
        poses: Sequence[np.ndarray | None] | None = None,
    ) -> None:
        """Draw the backdrop and each face for ``coeffs`` into the bound ``width`` x ``height`` framebuffer.

        With ``background=False`` the target is cleared to transparent instead and everything drawn is left
        premultiplied by its coverage, for a pass that composites the backdrop itself (the offscreen resolve).
        ``right_coeffs`` gives the right face coefficients of its own (a character's target weights), and
        ``poses`` each side's model matrix (see :meth:`FaceRenderer.draw`; None for none).
        """
        ctx = self.ctx
        _activate(ctx)
        per_side = self.side_coefficients(coeffs, right_coeffs)
        for renderer, c in zip(self.renderers, per_side, strict=True):  # the blend passes first
            renderer.prepare(c, mode, markers)
        ctx.viewport = (0, 0, width, height)
        fbo = ctx.fbo
        top, bottom = self.background_colors()
        if background:
            fbo.clear(*self.background, 1.0, depth=1.0)
            self._bg["u_top"].value = top
            self._bg["u_bottom"].value = bottom
        else:
            fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        sides = zip(self.renderers, self.cameras, self.viewports(width, height), per_side, strict=True)
        for i, (renderer, cam, vp, c) in enumerate(sides):
            if background:
                ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
                ctx.viewport = vp
                self._bg["u_aspect"].value = vp[2] / max(vp[3], 1)
                self._bg_vao.render(moderngl.TRIANGLES, vertices=3)
            pose = poses[i] if poses is not None and i < len(poses) else None
            renderer.draw(c, vp, cam, mode, markers, pose=pose)
        if self.right is not None:
            x = width // 2
            fbo.clear(*(np.array(bottom) * 0.7), 1.0, viewport=(x - 1, 0, 2, height))

    def side_coefficients(
        self,
        coeffs: np.ndarray | Sequence[float] | None,
        right_coeffs: np.ndarray | Sequence[float] | None = None,
    ) -> list:
        """The coefficients each drawn face takes: ``coeffs``, or on the right ``right_coeffs`` when given."""
        out = [coeffs]
        if self.right is not None:
            out.append(coeffs if right_coeffs is None else right_coeffs)
        return out

    def release(self) -> None:
        """Free the studio's own GPU objects (the renderers are released by their owner)."""
        self._bg_vao.release()
        self._bg.release()
