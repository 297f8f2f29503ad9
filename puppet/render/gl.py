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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import moderngl
import numpy as np

from puppet.capture.layout import FaceLayout
from puppet.face.model import FaceModel
from puppet.render.mesh import FaceMesh

__all__ = ["MAX_COMPONENTS", "MODES", "Camera", "FaceRenderer", "Studio"]

MAX_COMPONENTS = 64
"""Most coefficients a renderer takes (the size of the shader's uniform array)."""

MODES = ("surface", "wire")
"""The draw modes."""

DEFAULT_BACKGROUND = (0.22, 0.24, 0.28)
"""A cool slate grey (sRGB): the middle of the background gradient."""

# ------------------------------------------------------------------------------------------------------ GLSL
_COMMON = """
#version 330 core
uniform sampler2D u_basis;   // RGB32F, texels in rows of u_width
uniform int u_width;
uniform int u_k;
uniform float u_coeffs[64];

vec3 texel(int t) { return texelFetch(u_basis, ivec2(t % u_width, t / u_width), 0).xyz; }
"""

_BLEND_SURFACE_VS = (
    _COMMON
    + """
out vec3 v_world;            // captured by transform feedback: the vertex, then its (unnormalised) normal
out vec3 v_normal;

void main() {
    int base = gl_VertexID * 3 * (u_k + 1);
    int m = base + 3 * u_k;
    vec3 p = texel(m), tu = texel(m + 1), tv = texel(m + 2);
    for (int i = 0; i < u_k; ++i) {
        float c = u_coeffs[i];
        int t = base + 3 * i;
        p += c * texel(t);
        tu += c * texel(t + 1);
        tv += c * texel(t + 2);
    }
    v_world = p;
    v_normal = cross(tu, tv);
}
"""
)

_BLEND_WIRE_VS = (
    _COMMON
    + """
out vec3 v_world;            // captured by transform feedback

void main() {
    int base = gl_VertexID * (u_k + 1);
    vec3 p = texel(base + u_k);
    for (int i = 0; i < u_k; ++i) p += u_coeffs[i] * texel(base + i);
    v_world = p;
}
"""
)

_SURFACE_VS = """
#version 330 core
uniform mat4 u_view;
uniform mat4 u_proj;
in vec3 in_pos;
in vec3 in_normal;
in vec4 in_paint;            // rest-face position (mm); w unused
out vec3 v_view_pos;
out vec3 v_view_normal;
out vec4 v_paint;

void main() {
    vec4 vp = u_view * vec4(in_pos, 1.0);
    v_view_pos = vp.xyz;
    v_view_normal = mat3(u_view) * in_normal;
    v_paint = in_paint;
    gl_Position = u_proj * vp;
}
"""

_SURFACE_FS = """
#version 330 core
in vec3 v_view_pos;
in vec3 v_view_normal;
in vec4 v_paint;
out vec4 f_color;

uniform sampler2D u_paint;   // albedo (linear) and specular mask, over the rest face's (|x|, y)
uniform vec4 u_paint_box;    // |x| and y of the map's corner, and its width and height (mm)

void main() {
    vec3 n = normalize(v_view_normal);
    if (!gl_FrontFacing) n = -n;
    vec3 v = normalize(-v_view_pos);
    vec2 uv = (vec2(abs(v_paint.x), v_paint.y) - u_paint_box.xy) / u_paint_box.zw;
    vec4 paint = texture(u_paint, uv);
    vec3 albedo = paint.rgb;  // linearised when the map is made: no per-pixel pow
    float spec_mask = paint.a * 2.5;

    // lights in view space, so the face stays lit as the camera orbits
    vec3 key_dir = normalize(vec3(-0.45, 0.55, 0.70));
    vec3 fill_dir = normalize(vec3(0.75, 0.05, 0.55));
    vec3 rim_dir = normalize(vec3(0.30, 0.45, -0.85));
    vec3 key = vec3(1.00, 0.93, 0.84) * 2.2;
    vec3 fill = vec3(0.55, 0.66, 0.86) * 0.75;
    vec3 rim = vec3(0.90, 0.92, 1.00) * 0.6;
    float wrap = 0.25;
    float dk = max((dot(n, key_dir) + wrap) / (1.0 + wrap), 0.0);
    float df = max((dot(n, fill_dir) + wrap) / (1.0 + wrap), 0.0);
    vec3 sky = vec3(0.36, 0.40, 0.48), ground = vec3(0.20, 0.15, 0.12);
    vec3 ambient = mix(ground, sky, 0.5 + 0.5 * n.y) * 0.35;
    vec3 diffuse = albedo * (key * dk + fill * df + ambient);
    vec3 h = normalize(key_dir + v);
    float spec = pow(max(dot(n, h), 0.0), 28.0) * 0.10 * spec_mask * step(0.0, dot(n, key_dir));
    float f1 = 1.0 - max(dot(n, v), 0.0);
    float fres = f1 * f1 * f1;
    vec3 edge = rim * fres * max(dot(n, rim_dir) + 0.6, 0.0) * 0.5 + albedo * fres * 0.25;
    vec3 color = diffuse + key * spec + edge;
    color = color / (1.0 + 0.15 * color);           // a gentle shoulder instead of clipping
    f_color = vec4(pow(clamp(color, 0.0, 1.0), vec3(1.0 / 2.2)), 1.0);
}
"""

_WIRE_VS = """
#version 330 core
uniform mat4 u_view;
uniform mat4 u_proj;
uniform float u_bias;        // mm towards the camera, so an overlay sits on the skin
in vec3 in_pos;
in vec3 in_color;
out vec3 v_color;

void main() {
    v_color = in_color;
    vec4 vp = u_view * vec4(in_pos, 1.0);
    vp.xyz += normalize(-vp.xyz) * u_bias;
    gl_Position = u_proj * vp;
}
"""

_LINE_GS = """
#version 330 core
layout(lines) in;
layout(triangle_strip, max_vertices = 4) out;
uniform vec2 u_viewport;
uniform float u_size;        // line width in pixels
in vec3 v_color[];
out vec3 g_color;
out float g_across;          // pixels from the line's centre

void main() {
    vec4 a = gl_in[0].gl_Position, b = gl_in[1].gl_Position;
    if (a.w <= 0.0 || b.w <= 0.0) return;
    vec2 half_vp = 0.5 * u_viewport;
    vec2 d = (b.xy / b.w - a.xy / a.w) * half_vp;
    float len = length(d);
    d = len > 1e-6 ? d / len : vec2(1.0, 0.0);
    float hw = 0.5 * u_size + 1.0;
    vec2 off = vec2(-d.y, d.x) * hw / half_vp;
    vec4 pa[2] = vec4[2](a, b);
    for (int i = 0; i < 2; ++i) {
        for (int s = -1; s <= 1; s += 2) {
            gl_Position = pa[i] + vec4(off * float(s) * pa[i].w, 0.0, 0.0);
            g_color = v_color[i];
            g_across = float(s) * hw;
            EmitVertex();
        }
    }
    EndPrimitive();
}
"""

_LINE_FS = """
#version 330 core
uniform float u_size;
uniform vec4 u_tint;         // rgb multiplies the link colour, a is the opacity
in vec3 g_color;
in float g_across;
out vec4 f_color;

void main() {
    float a = clamp(0.5 * u_size + 0.5 - abs(g_across), 0.0, 1.0) * u_tint.a;
    if (a <= 0.0) discard;
    f_color = vec4(g_color * u_tint.rgb, a);
}
"""

_POINT_GS = """
#version 330 core
layout(points) in;
layout(triangle_strip, max_vertices = 4) out;
uniform vec2 u_viewport;
uniform float u_size;        // dot diameter in pixels
in vec3 v_color[];
out vec3 g_color;
out vec2 g_offset;           // pixels from the dot's centre

void main() {
    vec4 c = gl_in[0].gl_Position;
    if (c.w <= 0.0) return;
    float r = 0.5 * u_size + 1.0;
    for (int i = 0; i < 4; ++i) {
        vec2 o = vec2(i % 2 == 0 ? -r : r, i < 2 ? -r : r);
        gl_Position = c + vec4(o / (0.5 * u_viewport) * c.w, 0.0, 0.0);
        g_color = v_color[0];
        g_offset = o;
        EmitVertex();
    }
    EndPrimitive();
}
"""

_POINT_FS = """
#version 330 core
uniform float u_size;
in vec3 g_color;
in vec2 g_offset;
out vec4 f_color;

void main() {
    float r = 0.5 * u_size;
    float d = length(g_offset);
    float a = clamp(r + 0.5 - d, 0.0, 1.0);
    if (a <= 0.0) discard;
    vec2 s = g_offset / r;
    vec3 n = vec3(s.x, -s.y, sqrt(max(1.0 - dot(s, s), 0.0)));
    vec3 l = normalize(vec3(-0.4, 0.5, 0.75));
    vec3 c = g_color * (0.35 + 0.75 * max(dot(n, l), 0.0));
    c += vec3(0.35) * pow(max(dot(n, normalize(l + vec3(0.0, 0.0, 1.0))), 0.0), 24.0);
    c = mix(c, g_color * 0.3, smoothstep(r - 0.4 - 0.12 * r, r - 0.1, d));   // a dark outline reads on skin too
    f_color = vec4(c, a);
}
"""

_BACKGROUND_VS = """
#version 330 core
out vec2 v_uv;
void main() {
    vec2 p = vec2((gl_VertexID << 1) & 2, gl_VertexID & 2);
    v_uv = p;
    gl_Position = vec4(2.0 * p - 1.0, 0.0, 1.0);
}
"""

BACKGROUND_GLSL = """
uniform vec3 u_top;
uniform vec3 u_bottom;

// the studio backdrop at uv (0..1 over one face's viewport): a vertical gradient, a vignette, a soft glow
vec3 studio_background(vec2 uv, float aspect) {
    vec3 c = mix(u_bottom, u_top, smoothstep(0.0, 1.0, uv.y));
    vec2 d = (uv - vec2(0.5, 0.55)) * vec2(aspect, 1.0);
    c *= 1.0 - 0.35 * smoothstep(0.25, 0.95, length(d));
    c += 0.05 * (1.0 - smoothstep(0.0, 0.55, length(d)));
    return c;
}
"""
"""GLSL of the backdrop (uniforms ``u_top``, ``u_bottom``), shared with the offscreen resolve pass."""

_BACKGROUND_FS = (
    """
#version 330 core
"""
    + BACKGROUND_GLSL
    + """
uniform float u_aspect;
in vec2 v_uv;
out vec4 f_color;
void main() {
    f_color = vec4(studio_background(v_uv, u_aspect), 1.0);
}
"""
)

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


# ------------------------------------------------------------------------------------------------------ paint
_SKIN = (0.86, 0.66, 0.56)
_LIP = (0.74, 0.42, 0.40)
_BROW = (0.30, 0.21, 0.16)
_SCLERA = (0.86, 0.84, 0.80)
_IRIS = (0.33, 0.22, 0.14)
PAINT_MM_PER_TEXEL = 0.2
"""Resolution of the painted albedo map (mm of rest face per texel)."""


def _smoothstep(e0: float | np.ndarray, e1: float | np.ndarray, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / np.maximum(np.asarray(e1) - e0, 1e-9), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _polyline_distance(q: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Distance from points q (..., 2) to the polyline through ``pts`` (n, 2)."""
    d = np.full(q.shape[:-1], np.inf)
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        ab = b - a
        h = np.clip(((q - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(q - a - h[..., None] * ab, axis=-1))
    return d


def _side_points(mesh: FaceMesh, region: str, midline: bool = False) -> np.ndarray:
    """(|x|, y) on the mean face of a region's markers on the +x side (and the midline, when asked)."""
    idx = mesh.region(region)
    pts = mesh.mean[idx][:, :2] if len(idx) else np.zeros((0, 2))
    pts = pts[pts[:, 0] > (-2.0 if midline else 1e-6)].copy()  # a fitted midline marker sits at x ~ 0
    pts[:, 0] = np.maximum(pts[:, 0], 0.0)
    return pts[np.argsort(pts[:, 0])]


def paint_map(
    mesh: FaceMesh, mm_per_texel: float = PAINT_MM_PER_TEXEL, skin: Sequence[float] | None = None
) -> tuple[np.ndarray, tuple]:
    """The face's albedo map: skin with lips, brows and eyes painted where the layout's regions are, over the
    rest face's (|x|, y) (one map for both sides of a symmetric face). Returns (H, W, 4) uint8, sRGB albedo and
    a specular mask, and ``(x0, y0, width_mm, height_mm)`` placing it. Drawn once, sampled with mipmaps.
    ``skin`` is the sRGB skin colour (a face file may carry one as ``metadata["skin"]``: the fox's fur)."""
    rest = (mesh.S @ mesh.mean) if mesh.n_vertices else mesh.mean
    if mesh.is_mesh_face:  # a bound mesh has no layout regions to paint: plain skin over its whole extent
        tone = np.array(_SKIN if skin is None else skin, dtype=np.float64)[:3]
        rgba = np.empty((2, 2, 4), dtype=np.uint8)
        rgba[..., :3] = np.round(np.clip(tone, 0, 1) * 255)
        rgba[..., 3] = 102  # the plain skin's specular mask, 1 / 2.5
        lo, hi = rest.min(axis=0), rest.max(axis=0)
        span = float(max(np.abs(lo[0]), np.abs(hi[0]), 1e-6))
        return rgba, (0.0, float(lo[1]), span, float(max(hi[1] - lo[1], 1e-6)))
    x1 = float(np.abs(rest[:, 0]).max()) + 2.0
    y0, y1 = float(rest[:, 1].min()) - 2.0, float(rest[:, 1].max()) + 2.0
    w = max(int(np.ceil(x1 / mm_per_texel)), 2)
    h = max(int(np.ceil((y1 - y0) / mm_per_texel)), 2)
    u = (np.arange(w) + 0.5) * mm_per_texel
    v = y0 + (np.arange(h) + 0.5) * mm_per_texel
    q = np.stack(np.meshgrid(u, v), axis=-1).astype(np.float32)  # (h, w, 2)
    aa = mm_per_texel
    skin = np.array(_SKIN if skin is None else skin, dtype=np.float64)[:3] ** 2.2
    albedo = np.broadcast_to(skin, (h, w, 3)).astype(np.float32)
    spec = np.ones((h, w), dtype=np.float32)
    symmetric = mesh.layout.symmetry_axis == 0

    def band(d: np.ndarray, width: np.ndarray | float) -> np.ndarray:
        return 1.0 - _smoothstep(np.asarray(width) - aa, np.asarray(width) + aa, d)

    def mix(amount: np.ndarray, color: Sequence[float]) -> None:
        albedo[:] = albedo + (np.array(color) ** 2.2 - albedo) * amount[..., None]

    corner = _side_points(mesh, "mouth_corners")
    up, lo = _side_points(mesh, "upper_lip", True), _side_points(mesh, "lower_lip", True)
    if symmetric and len(corner) and len(up) and len(lo):
        c = corner[-1]
        scale = float(c[0]) / 25.0
        taper = np.clip(1.0 - (q[..., 0] / (c[0] + 0.5)) ** 4, 0.01, 1.0) ** 0.35
        lip = np.maximum(
            band(_polyline_distance(q, np.vstack([up, c])), 6.0 * scale * taper),
            band(_polyline_distance(q, np.vstack([lo, c])), 7.5 * scale * taper),
        )
        mix(lip, _LIP)
        spec *= 1.0 - 0.6 * lip
    brows = _side_points(mesh, "brows")
    if symmetric and len(brows) >= 2:
        mix(0.75 * band(_polyline_distance(q, brows + [0.0, 0.5]), 2.6), _BROW)
    eyes = _side_points(mesh, "eyes")
    if symmetric and len(eyes) >= 2:
        elo, ehi = eyes.min(0), eyes.max(0)
        centre = (elo + ehi) / 2
        ry = max((ehi[1] - elo[1]) * 0.42, 2.0)
        rx = max(ry * 2.5, (ehi[0] - elo[0]) / 2)
        e = (q - centre) / [rx, ry]
        lid = (1.0 - e[..., 0] ** 2) - np.abs(e[..., 1])
        lid_aa = aa / ry
        socket = 1.0 - _smoothstep(-0.9, 0.2, lid)  # a soft shadow around the eye
        albedo *= (0.78 + 0.22 * socket)[..., None]
        r = np.hypot(e[..., 0] * rx, e[..., 1] * ry) / ry
        raa = aa / ry
        t_iris = _smoothstep(0.95 - raa, 0.95 + raa, r)[..., None]
        eye = np.array(_IRIS) ** 2.2 * (1 - t_iris) + np.array(_SCLERA) ** 2.2 * t_iris
        t_pupil = _smoothstep(0.40 - raa, 0.40 + raa, r)[..., None]
        eye = 0.03**2.2 * (1 - t_pupil) + eye * t_pupil
        eye *= (0.35 + 0.65 * _smoothstep(0.0, 0.35, lid))[..., None]  # lash line and lid shadow
        open_ = _smoothstep(-lid_aa, lid_aa, lid)
        albedo[:] = albedo + (eye - albedo) * open_[..., None]
        spec = spec + (2.5 - spec) * open_
    rgba = np.empty((h, w, 4), dtype=np.uint8)
    rgba[..., :3] = np.round(np.clip(albedo, 0, 1) ** (1 / 2.2) * 255)
    rgba[..., 3] = np.round(np.clip(spec / 2.5, 0, 1) * 255)
    return rgba, (0.0, y0, w * mm_per_texel, h * mm_per_texel)


# ------------------------------------------------------------------------------------------------------ camera
def _normalize(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


_UP = (0.0, 1.0, 0.0)


def look_at(eye: np.ndarray, target: np.ndarray, up: Sequence[float] = _UP) -> np.ndarray:
    """The (4, 4) view matrix (column-vector convention) of a camera at ``eye`` looking at ``target``."""
    f = _normalize(np.asarray(target, float) - np.asarray(eye, float))
    s = _normalize(np.cross(f, np.asarray(up, float)))
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ np.asarray(eye, float)
    return m


def perspective(fov_y: float, aspect: float, near: float, far: float) -> np.ndarray:
    """The (4, 4) OpenGL perspective projection for a vertical field of view ``fov_y`` in degrees."""
    f = 1.0 / math.tan(math.radians(fov_y) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


@dataclass
class Camera:
    """An orbit camera around ``target``: ``yaw`` (degrees, about +y; 0 looks at the face from +z), ``pitch``
    (degrees, positive looks down from above), ``distance`` (mm) and vertical ``fov`` (degrees).

    :meth:`frame` fits a bounding box into the view and records that pose as the one :meth:`reset` restores.
    """

    target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    distance: float = 400.0
    yaw: float = 0.0
    pitch: float = 0.0
    fov: float = 30.0
    radius: float = 100.0
    _home: tuple | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.target = np.asarray(self.target, dtype=np.float64).reshape(3)
        if self._home is None:
            self._home = (self.target.copy(), self.distance, self.yaw, self.pitch, self.fov)

    @classmethod
    def framing(
        cls,
        lo: Sequence[float],
        hi: Sequence[float],
        aspect: float = 1.0,
        yaw: float = 10.0,
        pitch: float = 4.0,
        fov: float = 30.0,
        margin: float = 1.12,
    ) -> Camera:
        """A camera that frames the box ``lo``..``hi`` for viewports of width/height ``aspect``, by default a
        little from the subject's left and above, so the nose and brows read in relief."""
        cam = cls(yaw=yaw, pitch=pitch, fov=fov)
        cam.frame(lo, hi, aspect, margin)
        return cam

    def frame(self, lo: Sequence[float], hi: Sequence[float], aspect: float = 1.0, margin: float = 1.12) -> None:
        """Aim at the centre of the box ``lo``..``hi`` from the distance that fits it; that is the home pose."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        half = np.maximum((hi - lo) / 2.0, 1e-6)
        t = math.tan(math.radians(self.fov) / 2.0)
        fit = max(half[1] / t, half[0] / (t * max(aspect, 1e-6)))
        self.target = (lo + hi) / 2.0
        self.radius = float(np.linalg.norm(half))
        self.distance = float(fit * margin + half[2])
        self._home = (self.target.copy(), self.distance, self.yaw, self.pitch, self.fov)

    def orbit(self, dx: float, dy: float) -> None:
        """Turn about the target by ``dx`` degrees of yaw and ``dy`` of pitch (pitch stays within +-85)."""
        self.yaw = (self.yaw + dx + 180.0) % 360.0 - 180.0
        self.pitch = float(np.clip(self.pitch + dy, -85.0, 85.0))

    def zoom(self, factor: float) -> None:
        """Move towards (factor < 1) or away from (factor > 1) the target, within sensible limits."""
        if factor <= 0:
            raise ValueError(f"zoom factor must be positive, got {factor}")
        self.distance = float(np.clip(self.distance * factor, 0.6 * self.radius, 40.0 * self.radius))

    def reset(self) -> None:
        """Return to the home pose (the last :meth:`frame`, or the pose the camera was made with)."""
        target, self.distance, self.yaw, self.pitch, self.fov = self._home
        self.target = target.copy()

    @property
    def eye(self) -> np.ndarray:
        """The camera's position (mm)."""
        y, p = math.radians(self.yaw), math.radians(self.pitch)
        d = np.array([math.cos(p) * math.sin(y), math.sin(p), math.cos(p) * math.cos(y)])
        return self.target + self.distance * d

    def view(self) -> np.ndarray:
        """The (4, 4) float64 view matrix."""
        return look_at(self.eye, self.target)

    def projection(self, aspect: float) -> np.ndarray:
        """The (4, 4) float64 projection for a viewport of width/height ``aspect``."""
        near = max(self.distance - 4.0 * self.radius, 0.02 * self.distance)
        far = self.distance + 4.0 * self.radius
        return perspective(self.fov, aspect, near, far)

    def project(self, points: np.ndarray, viewport: Sequence[int], height: int | None = None) -> np.ndarray:
        """Pixel positions (N, 2) as (column, row) of world points (N, 3) drawn in ``viewport`` (x, y, w, h, GL
        style: y from the bottom) of a framebuffer ``height`` pixels tall (default: the viewport's top)."""
        x0, y0, w, h = (float(v) for v in viewport)
        total = float(height) if height is not None else y0 + h
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        clip = np.c_[pts, np.ones(len(pts))] @ (self.projection(w / h) @ self.view()).T
        ndc = clip[:, :2] / clip[:, 3:4]
        col = x0 + (ndc[:, 0] + 1.0) * 0.5 * w
        row = total - (y0 + (ndc[:, 1] + 1.0) * 0.5 * h)
        return np.stack([col, row], axis=1)


def _activate(ctx: moderngl.Context) -> None:
    """Make ``ctx`` current (it stays current): several contexts may live in one process, e.g. two studios."""
    ctx.__enter__()


def _mat(m: np.ndarray) -> bytes:
    """A numpy (4, 4) matrix as the column-major float32 bytes GLSL expects."""
    return np.ascontiguousarray(m.T, dtype=np.float32).tobytes()


def _srgb_to_linear(c: Sequence[float]) -> tuple[float, float, float]:
    return tuple(float(v) ** 2.2 for v in c)  # type: ignore[return-value]


# ------------------------------------------------------------------------------------------------------ renderer
class FaceRenderer:
    """One face model on the GPU: its basis uploaded once, drawn as a lit surface or the marker wireframe.

    Each frame runs two passes: a blend pass, where a vertex shader computes every vertex (and its normal) from
    ``gl_VertexID``, the basis texture and the coefficient uniforms and transform feedback stores the result in
    a vertex buffer, exactly once per vertex; then the draw, which reads that buffer like any mesh. (Blending in
    the drawing shader instead makes software rasterisers re-blend shared vertices of indexed triangles several
    times over.) ``levels`` is the Loop subdivision level of the surface (3: 1,880 vertices for the default
    face; see :mod:`puppet.render.mesh`). Each method makes ``ctx`` current first.
    """

    def __init__(
        self,
        ctx: moderngl.Context,
        model: FaceModel,
        layout: FaceLayout | None = None,
        levels: int = 3,
    ) -> None:
        self.ctx = ctx
        _activate(ctx)
        self._layout = layout
        self._levels = int(levels)
        self._objects: list = []
        self._max_tex = int(ctx.info.get("GL_MAX_TEXTURE_SIZE", 8192))
        self._coeffs = np.zeros(MAX_COMPONENTS, dtype=np.float32)
        self._blended: dict[str, bytes | None] = {"surface": None, "wire": None}
        self._paint_tex: moderngl.Texture | None = None
        self._blend_surface = ctx.program(vertex_shader=_BLEND_SURFACE_VS, varyings=["v_world", "v_normal"])
        self._blend_wire = ctx.program(vertex_shader=_BLEND_WIRE_VS, varyings=["v_world"])
        self._surface_prog = ctx.program(vertex_shader=_SURFACE_VS, fragment_shader=_SURFACE_FS)
        self._line_prog = ctx.program(vertex_shader=_WIRE_VS, geometry_shader=_LINE_GS, fragment_shader=_LINE_FS)
        self._point_prog = ctx.program(
            vertex_shader=_WIRE_VS, geometry_shader=_POINT_GS, fragment_shader=_POINT_FS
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
        self._build(model)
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

    def _wire_texels(self) -> np.ndarray:
        return self.mesh.wire_basis().transpose(1, 0, 2).reshape(-1, 3)  # (M (k+1), 3)

    def _build(self, model: FaceModel) -> None:
        """(Re)make the mesh and every per-face GPU object for ``model``."""
        if model.k > MAX_COMPONENTS:
            raise ValueError(f"the renderer takes up to {MAX_COMPONENTS} components; this model has {model.k}")
        self._release_objects()
        self.model = model
        self.mesh = FaceMesh.from_model(model, self._layout, self._levels)
        mesh = self.mesh
        ctx = self.ctx
        self._surface_tex, self._surface_width = self._texture(self._surface_texels())
        self._wire_tex, self._wire_width = self._texture(self._wire_texels())
        n_surf = mesh.n_vertices if len(mesh.triangles) else 0
        self._surface_vbo = self._buffer(reserve=max(n_surf, 1) * 24)
        self._wire_vbo = self._buffer(reserve=mesh.n_wire * 12)
        self._paint_buf = self._buffer(self._paint())
        colors = np.tile(np.array(_MARKER_COLOR, np.float32), (mesh.n_wire, 1))
        for region in mesh.layout.regions:
            if region in _REGION_COLORS:
                colors[mesh.region(region)] = _REGION_COLORS[region]
        colors_buf = self._buffer(colors)
        link_colors_buf = self._buffer(np.tile(np.array(_LINK_COLOR, np.float32), (mesh.n_wire, 1)))
        tri_buf = self._buffer(mesh.triangles.astype(np.int32))
        link_buf = self._buffer(mesh.links.astype(np.int32))
        self._blend_surface_vao = ctx.vertex_array(self._blend_surface, [])
        self._blend_wire_vao = ctx.vertex_array(self._blend_wire, [])
        self._surface_vao = ctx.vertex_array(
            self._surface_prog,
            [(self._surface_vbo, "3f 3f", "in_pos", "in_normal"), (self._paint_buf, "4f", "in_paint")],
            index_buffer=tri_buf,
            index_element_size=4,
        )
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
            self._surface_vao,
            self._line_vao,
            self._point_vao,
        ]
        self._n_surface = n_surf
        self._n_tri_indices = int(mesh.triangles.size)
        self._n_link_indices = int(mesh.links.size)
        # an overlay sits this far in front of the surface: the most a marker lies under the subdivided skin
        gap = np.linalg.norm(mesh.S[: mesh.n_markers] @ mesh.mean - mesh.mean, axis=1).max() if n_surf else 0.0
        self._overlay_bias = float(gap) + 2.0
        self._blended = {"surface": None, "wire": None}
        self._paint_uniforms()

    def _paint(self) -> np.ndarray:
        """Static per-vertex data: the rest-face position the painted eyes, brows and lips are drawn in."""
        rest = self.mesh.S @ self.mesh.mean
        return np.c_[rest, np.zeros(len(rest))].astype(np.float32)

    def _paint_uniforms(self) -> None:
        """(Re)draw the albedo map of the painted eyes, brows and lips and point the surface shader at it."""
        rgba, box = paint_map(self.mesh, skin=self.model.metadata.get("skin"))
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
        self._surface_prog["u_paint_box"].value = tuple(float(b) for b in box)

    # -------------------------------------------------------------------------------------------- per frame
    def update_face(self, model: FaceModel) -> None:
        """Take an edited model: the same markers re-upload the bases in place, new markers rebuild the mesh."""
        _activate(self.ctx)
        mesh_face = (model.metadata or {}).get("kind") == "mesh" or self.mesh.is_mesh_face
        if list(model.names) == self.mesh.names and model.k == self.mesh.k and not mesh_face:
            self.model = model
            self.mesh.set_model(model)
            if self._n_surface:
                self._write_texels(self._surface_tex, self._surface_texels())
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
            vao.transform(vbo, mode=moderngl.POINTS, vertices=n)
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
    ) -> None:
        """Draw the face for ``coeffs`` (k,) into ``viewport`` (x, y, w, h) of the bound framebuffer.

        ``mode`` is ``"surface"`` or ``"wire"``; ``markers`` overlays the wireframe on the surface. Missing
        coefficients are zero and extra ones ignored. The caller clears; depth test and blending are set here.
        """
        if mode not in MODES:
            raise ValueError(f"unknown draw mode {mode!r}: use one of {', '.join(MODES)}")
        cam = camera or self.camera
        ctx = self.ctx
        _activate(ctx)
        x, y, w, h = (int(v) for v in viewport)
        view, proj = _mat(cam.view()), _mat(cam.projection(w / max(h, 1)))
        surface = mode == "surface" and self._n_surface > 0
        self.prepare(coeffs, mode, markers)
        ctx.viewport = (x, y, w, h)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.disable(moderngl.CULL_FACE)
        if surface:
            ctx.disable(moderngl.BLEND)
            prog = self._surface_prog
            self._paint_tex.use(1)
            prog["u_paint"].value = 1
            prog["u_view"].write(view)
            prog["u_proj"].write(proj)
            self._surface_vao.render(moderngl.TRIANGLES, vertices=self._n_tri_indices)
        if not surface or markers:
            self._draw_wire((w, h), view, proj, overlay=surface)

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
        for prog in self._programs:
            prog.release()
        self._programs = []
        self._tf_fbo.release()
        self._tf_rb.release()


# ------------------------------------------------------------------------------------------------------ studio
class Studio:
    """Two faces side by side (left and right halves) with the same coefficients, or one face when ``right`` is
    None: the original and an edit, two models, or one model at two levels.

    Each side has a camera (``cameras``); by default the right side shares the left one, so orbiting turns both.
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
            if right is not None:
                rlo, rhi = right.mesh.bounds()
                lo, hi = np.minimum(lo, rlo), np.maximum(hi, rhi)
            camera = Camera.framing(lo, hi, aspect=aspect or (0.89 if right is not None else 1.78))
        self.camera = camera
        self.right_camera = right_camera
        self._bg = ctx.program(vertex_shader=_BACKGROUND_VS, fragment_shader=_BACKGROUND_FS)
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
        """Re-fit the cameras to a framebuffer of this size (the faces centred and filling their halves)."""
        vp = self.viewports(width, height)[0]
        lo = np.min([r.mesh.bounds()[0] for r in self.renderers], axis=0)
        hi = np.max([r.mesh.bounds()[1] for r in self.renderers], axis=0)
        for cam in {id(c): c for c in self.cameras}.values():
            cam.frame(lo, hi, vp[2] / max(vp[3], 1))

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
    ) -> None:
        """Draw the backdrop and each face for ``coeffs`` into the bound ``width`` x ``height`` framebuffer.

        With ``background=False`` the target is cleared to transparent instead and everything drawn is left
        premultiplied by its coverage, for a pass that composites the backdrop itself (the offscreen resolve).
        """
        ctx = self.ctx
        _activate(ctx)
        for renderer in self.renderers:  # the blend passes first, before the target is touched
            renderer.prepare(coeffs, mode, markers)
        ctx.viewport = (0, 0, width, height)
        fbo = ctx.fbo
        top, bottom = self.background_colors()
        if background:
            fbo.clear(*self.background, 1.0, depth=1.0)
            self._bg["u_top"].value = top
            self._bg["u_bottom"].value = bottom
        else:
            fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        for renderer, cam, vp in zip(self.renderers, self.cameras, self.viewports(width, height), strict=True):
            if background:
                ctx.disable(moderngl.DEPTH_TEST | moderngl.BLEND)
                ctx.viewport = vp
                self._bg["u_aspect"].value = vp[2] / max(vp[3], 1)
                self._bg_vao.render(moderngl.TRIANGLES, vertices=3)
            renderer.draw(coeffs, vp, cam, mode, markers)
        if self.right is not None:
            x = width // 2
            fbo.clear(*(np.array(bottom) * 0.7), 1.0, viewport=(x - 1, 0, 2, height))

    def release(self) -> None:
        """Free the studio's own GPU objects (the renderers are released by their owner)."""
        self._bg_vao.release()
        self._bg.release()
