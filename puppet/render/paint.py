"""The face's albedo, in pure numpy (no OpenGL): the painted map over the rest face and the rig's materials.

Every face gets :func:`paint_map`, a map of skin with lips, brows and eyes painted where the layout's regions are,
over the rest face's (|x|, y). A rig face (the shipped ICT-FaceKit head, :mod:`puppet.render.rig`) also gets a
material per vertex from its part (:func:`rig_materials`), all from one table, :data:`MATERIALS` (what each
material looks like) and :data:`RIG_PARTS` (which part wears which): skin and lips painted in the map, sclera,
iris and pupil, teeth, gums and tongue, the dark mouth and eye sockets, lashes drawn as strands, and the kit's
transparent helper layers (lacrimal fluid, eye blend, eye occlusion) not drawn at all.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from puppet.diskcache import cached_arrays
from puppet.render.mesh import FaceMesh
from puppet.render.rig import eye_geometry, lash_coordinates, part_index, unit_mm

__all__ = [
    "DETAILS",
    "LAYERS",
    "MATERIALS",
    "PAINT_MM_PER_TEXEL",
    "RIG_PARTS",
    "Material",
    "RigMaterials",
    "paint_map",
    "rig_materials",
]

_SKIN = (0.86, 0.66, 0.56)
_LIP = (0.74, 0.42, 0.40)
_BROW = (0.30, 0.21, 0.16)
_SCLERA = (0.86, 0.84, 0.80)
_IRIS = (0.33, 0.22, 0.14)
PAINT_MM_PER_TEXEL = 0.2
"""Resolution of the painted albedo map (mm of rest face per texel)."""


@dataclass(frozen=True)
class Material:
    """How one material looks: its ``albedo`` (sRGB), a ``specular`` weight (1 is skin's), the ``detail`` the
    surface shader draws on it (:data:`DETAILS`), its ``layer`` (:data:`LAYERS`), ``occlusion``, how much it
    darkens where the face hides it (a baked ambient occlusion, since the shading casts no shadows): inside the
    mouth, the deeper behind the lips; on the eyeball, the farther from the iris, under the lids; and whether it
    is ``two_sided``: seen from behind as well (the lash cards; the iris, whose inside shows through the pupil).
    The kit winds every other part towards where it is seen from, so their back faces are culled."""

    albedo: tuple[float, float, float]
    specular: float = 1.0
    detail: str = "plain"
    layer: str = "opaque"
    occlusion: float = 0.0
    two_sided: bool = False


DETAILS = {"plain": 0, "iris": 1, "cornea": 2, "lashes": 3}
"""The patterns the surface shader draws (its ``v_detail.x``): none; the iris with its pupil, over coordinates in
iris radii; the clear cornea over the sclera, with its opacity; lash strands, over (along the lid, root to tip)."""

LAYERS = {"opaque": 0, "blend": 1, "hidden": 2}
"""Draw order: opaque triangles first, then the blended ones (cornea, then lashes) over them; hidden ones never."""

MATERIALS: dict[str, Material] = {
    "skin": Material(_SKIN, 1.0),
    "lips": Material((0.78, 0.44, 0.42), 0.5),
    "lid_rims": Material((0.74, 0.47, 0.44), 0.4),
    "brows": Material((0.24, 0.16, 0.12), 0.6),
    "sclera": Material((0.84, 0.82, 0.78), 1.6, "cornea", "blend", occlusion=0.6),
    "iris": Material((0.40, 0.25, 0.13), 0.0, "iris", two_sided=True),
    "teeth": Material((0.92, 0.88, 0.76), 1.4, occlusion=0.8),
    "gums_and_tongue": Material((0.62, 0.25, 0.27), 1.0, occlusion=0.85),
    "mouth_socket": Material((0.30, 0.11, 0.09), 0.4, occlusion=0.8),
    "eye_socket": Material((0.30, 0.17, 0.15), 0.3),
    "eyelashes": Material((0.06, 0.045, 0.04), 0.2, "lashes", "blend", two_sided=True),
    "fur": Material((0.80, 0.36, 0.12), 0.35),
    "hidden": Material((0.0, 0.0, 0.0), 0.0, layer="hidden"),
}
"""Every material a face is drawn with (skin, lips and brows are painted in the map; the rest are the rig's;
``fur`` is the skin of a face with its own colours, ``FaceModel.albedo``: the albedo is the face's, the sheen
fur's)."""

RIG_PARTS: dict[str, str | tuple[str, str]] = {
    "face": "skin",
    "head_and_neck": "skin",
    "mouth_socket": "mouth_socket",
    "eye_socket": "eye_socket",
    "gums_and_tongue": "gums_and_tongue",
    "teeth": "teeth",
    "eyeball": ("sclera", "iris"),  # the outer shell (sclera, clear over the cornea), the inner (the iris)
    "lacrimal_fluid": "hidden",
    "eye_blend": "hidden",
    "eye_occlusion": "hidden",
    "eyelashes": "eyelashes",
}
"""The material of each part of the rig (``_left``/``_right`` dropped); a part not listed is skin. The face part
samples the painted map (lips, brows); the others take their material's plain albedo."""

MOUTH_DEPTH_MM = 35.0
"""Depth behind the lips (mm of rest face) at which the inside of the mouth is fully occluded."""


def _smoothstep(e0: float | np.ndarray, e1: float | np.ndarray, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / np.maximum(np.asarray(e1) - e0, 1e-9), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _polyline_distance(q: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Distance from points q (..., 2) to the polyline through ``pts`` (n, 2)."""
    qx, qy = q[..., 0], q[..., 1]
    d2 = np.full(q.shape[:-1], np.inf)
    for (ax, ay), (bx, by) in zip(pts[:-1].tolist(), pts[1:].tolist(), strict=True):
        abx, aby = bx - ax, by - ay
        px, py = qx - ax, qy - ay
        h = np.clip((px * abx + py * aby) * (1.0 / max(abx * abx + aby * aby, 1e-12)), 0.0, 1.0)
        ex, ey = px - h * abx, py - h * aby
        np.minimum(d2, ex * ex + ey * ey, out=d2)
    return np.sqrt(d2)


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
    if mesh.rig is not None:  # the rig's own lips and brows, found by its landmarks
        return _rig_paint_map(mesh, mm_per_texel, skin)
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


# ------------------------------------------------------------------------------------------------------ the rig
def _linear(color: Sequence[float]) -> np.ndarray:
    return np.asarray(color, dtype=np.float64)[:3] ** 2.2


@dataclass(frozen=True, eq=False)
class RigMaterials:
    """Per vertex of a rig face: ``material`` (V, 4) float32, the linear albedo and the specular weight; ``detail``
    (V, 4) float32, the shader's pattern (:data:`DETAILS`) and its coordinates; ``painted`` (V,) float32, 1 where
    the painted map applies (the face part), 0 where the material's plain albedo does; ``layer`` (V,) int, the
    :data:`LAYERS` code; ``two_sided`` (V,) bool, whether its material is seen from behind too."""

    material: np.ndarray
    detail: np.ndarray
    painted: np.ndarray
    layer: np.ndarray
    two_sided: np.ndarray

    def order(self, triangles: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int, bool, bool, int]]]:
        """The triangles in draw order, the hidden ones left out, and the batches to draw them in, each
        ``(first triangle, count, cull back faces, blended, detail)``: the opaque ones (plain, then the iris; the
        culled before the two-sided), then the blended ones (the cornea before the lashes)."""
        tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
        layer = self.layer[tris].max(axis=1)
        detail = self.detail[tris[:, 0], 0].astype(np.int64)
        two = self.two_sided[tris].any(axis=1)
        keep = np.flatnonzero(layer != LAYERS["hidden"])
        keep = keep[np.lexsort((two[keep], detail[keep], layer[keep]))]
        if not len(keep):
            return tris[:0], []
        key = np.c_[layer[keep], detail[keep], two[keep]]
        starts = np.flatnonzero(np.r_[True, np.any(key[1:] != key[:-1], axis=1)])
        ends = np.r_[starts[1:], len(keep)]
        batches = [
            (int(a), int(b - a), not bool(key[a, 2]), bool(key[a, 0] == LAYERS["blend"]), int(key[a, 1]))
            for a, b in zip(starts, ends, strict=True)
        ]
        return tris[keep], batches


def _part_material(part: str) -> str | tuple[str, str]:
    base = part.removesuffix("_left").removesuffix("_right")
    return RIG_PARTS.get(base, "skin")


def rig_materials(mesh: FaceMesh, albedo: np.ndarray | None = None) -> RigMaterials:
    """Each vertex's material from its part (:data:`RIG_PARTS`, :data:`MATERIALS`), with the geometry its
    pattern needs: iris coordinates on both eyeball shells, strand coordinates on the lashes, and the depth
    into the mouth for the baked occlusion of the teeth, tongue and mouth socket. With ``albedo`` (V, 3) uint8
    sRGB, the face's own colours (``FaceModel.albedo``), the skin parts wear those as ``fur`` instead of the
    painted map; the eyes, teeth, mouth and lashes keep their materials."""
    rig = mesh.rig
    if rig is None:
        raise ValueError("rig_materials needs a rig face (metadata['rig'])")
    rest = mesh.mean
    n = len(rest)
    mm = unit_mm(mesh.units)
    names, which = part_index(rig.parts, n)
    material = np.zeros((n, 4))
    detail = np.zeros((n, 4))
    painted = np.zeros(n)
    layer = np.zeros(n, dtype=np.int64)
    two_sided = np.zeros(n, dtype=bool)
    lips = rest[rig.landmarks[48:68]]
    mouth_front = float(lips[:, 2].max())

    def put(idx: np.ndarray, name: str, hidden: np.ndarray | None = None) -> None:
        """Give vertices ``idx`` a material, darkened by ``hidden`` (0..1, default: the depth into the mouth)."""
        mat = MATERIALS[name]
        material[idx, :3] = _linear(mat.albedo)
        material[idx, 3] = mat.specular
        detail[idx, 0] = DETAILS[mat.detail]
        layer[idx] = LAYERS[mat.layer]
        two_sided[idx] = mat.two_sided
        if mat.occlusion:
            if hidden is None:
                hidden = np.clip((mouth_front - rest[idx, 2]) * mm / MOUTH_DEPTH_MM, 0.0, 1.0) ** 0.5
            material[idx] *= (1.0 - mat.occlusion * hidden)[:, None]

    put(np.arange(n), "skin")
    eyes = {}
    for part in names:  # the eyeballs first: the lashes are laid out about their eye
        a, b = rig.parts[part]
        if isinstance(_part_material(part), tuple) and b < n:
            eyes[part.rpartition("_")[2]] = eye_geometry(rest, rig.triangles, a, b)
    for i, part in enumerate(names):
        a, b = rig.parts[part]
        idx = np.flatnonzero(which == i)
        kind = _part_material(part)
        side = part.rpartition("_")[2]
        eye = eyes.get(side)
        if isinstance(kind, tuple):
            if eye is None:  # not two shells: the whole ball as its first material
                put(idx, kind[0])
                continue
            for shell, name in zip((eye.outer, eye.inner), kind, strict=True):
                theta, azimuth = eye.polar(rest[shell])
                # under the lids: the farther from the iris, and the upper lid's shadow above
                iris = eye.iris_deg
                lids = _smoothstep(iris, 2.2 * iris, theta)
                above = np.maximum(np.sin(azimuth), 0.0) * _smoothstep(0.8 * iris, 1.8 * iris, theta)
                put(shell, name, np.clip(lids + 0.5 * above, 0.0, 1.0))
                r = theta / eye.iris_deg
                detail[shell, 1:3] = np.c_[r * np.cos(azimuth), r * np.sin(azimuth)]
                detail[shell, 3] = eye.pupil_deg / eye.iris_deg
            continue
        if kind == "skin" and albedo is not None:  # the face's own colours, with fur's sheen
            put(idx, "fur")
            material[idx, :3] = (np.asarray(albedo, dtype=np.float64)[idx] / 255.0) ** 2.2
            continue
        put(idx, kind)
        if kind == "skin" and part == "face":
            painted[idx] = 1.0
        if MATERIALS[kind].detail == "lashes" and eye is not None:
            coords = lash_coordinates(rest, rig.triangles, a, b, eye)
            detail[a : b + 1, 1] = coords[:, 0] * mm
            detail[a : b + 1, 2] = coords[:, 1]
            detail[a : b + 1, 3] = coords[:, 2]
    return RigMaterials(
        material.astype(np.float32), detail.astype(np.float32), painted.astype(np.float32), layer, two_sided
    )


def _inside(q: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Whether points q (..., 2) lie inside the closed polygon ``poly`` (n, 2) (even-odd rule)."""
    inside = np.zeros(q.shape[:-1], dtype=bool)
    x, y = q[..., 0], q[..., 1]
    for (x0, y0), (x1, y1) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        if y0 == y1:
            continue
        crosses = (y0 > y) != (y1 > y)
        at = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (x < at)
    return inside


def cached_paint_map(
    mesh: FaceMesh, mm_per_texel: float = PAINT_MM_PER_TEXEL, skin: Sequence[float] | None = None
) -> tuple[np.ndarray, tuple]:
    """:func:`paint_map`; a rig face's kept on disk (:mod:`puppet.diskcache`) by what it is drawn from (the
    landmarks' rest positions, the units, the texel size, the skin), for the faces the studio opens on."""
    if mesh.rig is None:
        return paint_map(mesh, mm_per_texel, skin)
    lm = np.asarray(mesh.mean[mesh.rig.landmarks][:, :2], dtype=np.float64)
    inputs = [lm, str(mesh.units), float(mm_per_texel), None if skin is None else tuple(map(float, skin))]

    def build() -> dict[str, np.ndarray]:
        rgba, box = _rig_paint_map(mesh, mm_per_texel, skin)
        return {"rgba": rgba, "box": np.array(box, dtype=np.float64)}

    got = cached_arrays("paint", inputs, ("puppet/render/paint.py", "puppet/render/rig.py"), build)
    return got["rgba"], tuple(float(b) for b in got["box"])


def _rig_paint_map(mesh: FaceMesh, mm_per_texel: float, skin: Sequence[float] | None) -> tuple[np.ndarray, tuple]:
    """The rig face's map: its skin tone with the lips (inside the outer lip landmarks 48-59) and soft brows
    (along landmarks 22-26) painted, over the features' (|x|, y); the edge texels are plain skin, so the map's
    clamped border is the skin everywhere else."""
    assert mesh.rig is not None
    unit = unit_mm(mesh.units)
    lm = mesh.mean[mesh.rig.landmarks][:, :2]
    step = mm_per_texel / unit
    pad = 8.0 / unit
    x1 = float(np.abs(lm[17:68, 0]).max()) + pad
    y0, y1 = float(lm[48:68, 1].min()) - pad, float(lm[17:27, 1].max()) + pad
    w, h = max(int(np.ceil(x1 / step)), 2), max(int(np.ceil((y1 - y0) / step)), 2)
    u = (np.arange(w) + 0.5) * step
    v = y0 + (np.arange(h) + 0.5) * step
    q = np.stack(np.meshgrid(u, v), axis=-1)
    tone = _linear(MATERIALS["skin"].albedo if skin is None else skin)
    albedo = np.broadcast_to(tone, (h, w, 3)).copy()
    spec = np.full((h, w), MATERIALS["skin"].specular)

    def mix(amount: np.ndarray, name: str) -> None:
        mat = MATERIALS[name]
        albedo[:] = albedo + (_linear(mat.albedo) - albedo) * amount[..., None]
        spec[:] = spec + (mat.specular - spec) * amount

    outline = lm[48:60]
    edge = _polyline_distance(q, np.vstack([outline, outline[:1]]))
    signed = np.where(_inside(q, outline), -edge, edge)
    mix(0.9 * (1.0 - _smoothstep(-0.6 / unit, 0.9 / unit, signed)), "lips")
    eye = lm[42:48]  # the lid margins: inside the eye's outline and a little beyond
    edge = _polyline_distance(q, np.vstack([eye, eye[:1]]))
    signed = np.where(_inside(q, eye), -edge, edge)
    mix(0.8 * (1.0 - _smoothstep(0.3 / unit, 1.5 / unit, signed)), "lid_rims")
    brow = lm[22:27] - [0.0, 1.5 / unit]  # the landmarks run along the brow's upper edge
    brow = brow[np.argsort(brow[:, 0])]
    along = np.clip((q[..., 0] - brow[0, 0]) / max(brow[-1, 0] - brow[0, 0], 1e-9), 0.0, 1.0)
    half = (2.8 - 1.8 * along) / unit  # thick at the head, thin at the tail
    d = _polyline_distance(q, brow)
    # hairs: fine streaks, upright at the brow's head and lying down towards its tail (lost to the mipmaps
    # from afar, where they only thin the brow)
    tilt = np.radians(80.0 - 60.0 * np.sqrt(along))
    across = (q[..., 0] * np.sin(tilt) - q[..., 1] * np.cos(tilt)) * unit / 0.9
    lengthwise = (q[..., 0] * np.cos(tilt) + q[..., 1] * np.sin(tilt)) * unit / 5.0
    strand = np.floor(across)
    jitter = np.modf(np.sin(strand * 12.9898) * 43758.5453)[0]  # a hash per strand: where its hairs break
    hairs = (1.0 - _smoothstep(0.15, 0.45, np.abs(across - strand - 0.5))) * _smoothstep(
        0.1, 0.3, np.abs(np.modf(lengthwise + jitter)[0])
    )
    brows = 1.0 - _smoothstep(half - 1.6 / unit, half + 1.6 / unit, d)
    mix(0.8 * (0.6 + 0.4 * hairs) * brows, "brows")
    for border in (albedo[0], albedo[-1], albedo[:, -1]):  # clamped: the border is what lies beyond the map
        border[:] = tone
    for border in (spec[0], spec[-1], spec[:, -1]):
        border[:] = MATERIALS["skin"].specular
    rgba = np.empty((h, w, 4), dtype=np.uint8)
    rgba[..., :3] = np.round(np.clip(albedo, 0, 1) ** (1 / 2.2) * 255)
    rgba[..., 3] = np.round(np.clip(spec / 2.5, 0, 1) * 255)
    return rgba, (0.0, y0, w * step, h * step)
