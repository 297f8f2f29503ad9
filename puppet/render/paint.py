"""The face's painted albedo map (skin, lips, brows and eyes over the rest face), in pure numpy: no OpenGL."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from puppet.render.mesh import FaceMesh

__all__ = ["PAINT_MM_PER_TEXEL", "paint_map"]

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
