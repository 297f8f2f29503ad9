"""A fox made from the realistic head: the default "new face" beside a model fitted on the ICT-FaceKit head.

:func:`make_rig_fox` edits a rig model the way the paper's section 5 edits a new face: the mean is reshaped and
each component's displacement field is carried onto the new shape, so the fox plays from the same coefficients.
The reshaping is one smooth function of position, ``phi(p)`` (:func:`fox_warp`), applied to every vertex of the
head (skin, eyes, lashes, teeth, tongue and mouth socket alike, so nothing tears or leaves the mouth), and a
component's displacement ``d`` at a vertex becomes ``J d``, ``J`` the Jacobian of ``phi`` there.

``phi`` is built from falloff-weighted warps (all lengths in the head's centimetres, y up, z towards the viewer):

* the muzzle, in polar coordinates ``(r, theta)`` about the jaw hinge (a lateral axis through :data:`HINGE_YZ`,
  where the lower teeth turn under ``jawOpen``), over the lower face in front of it: the radius stretched
  (``r -> r + (s - 1) (softplus(r - r0) - softplus(r - r1))``: the face between the cheeks and the nose tip twice
  as long, the nose and chin carried out with it) and the angles folded towards a raised mouth line (the nose
  drawn down to it at one rate, the lower jaw at another), both fading out above the eyes and under the chin.
  Where the jaw turns the radius depends on ``r`` alone and the fold's rate is constant, and such a warp maps a
  turn about the hinge to a turn about the hinge: the human jaw's opening becomes the fox's long lower jaw
  swinging open about the same hinge, by the fold's rate, its tip further out (so it travels further than the
  human chin), teeth and tongue with it. The muzzle also narrows towards its tip;
* the cranium flattened above the brows and the forehead sloped back into the muzzle;
* two pointed ears raised from the scalp on the top-sides of the head (cones over elliptical patches of skin,
  lifted along an axis leaning out and back, their fronts pressed flat), and the kit's human ears pressed into
  the side of the head;
* each eye (eyeball, lids and lashes inside a sphere) moved rigidly, turned so that its outer corner rises
  (slanted eyes), blended into the warp around it by a radial falloff.

The fox's colours are an ``albedo`` per vertex: orange-red fur, a cream muzzle, cheeks, chin and throat, a black
nose and lips, dark ear tips and eye rims (the renderer keeps the eyes', teeth's, mouth's and lashes' materials).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from puppet.face.model import FaceModel

__all__ = [
    "BLACK",
    "CREAM",
    "DARK",
    "FUR",
    "HINGE_YZ",
    "FoxAnchors",
    "fox_albedo",
    "fox_anchors",
    "fox_warp",
    "jacobian",
    "make_rig_fox",
]

HINGE_YZ = (0.0, 2.0)
"""(y, z) cm of the jaw hinge, a lateral axis in front of the ears: near where the lower teeth turn about under
``jawOpen`` (fitted: (0.9, 2.6)) and under the default model's PC1 ((-0.2, 2.3))."""

# the muzzle (angles in degrees about the hinge, 0 straight ahead, positive up): each window is full between its
# middle two angles and fades out to its outer two
_STRETCH_WINDOW = (-76.0, -52.0, 10.0, 45.0)  # the radial stretch: the face down to the chin, not the throat
_FOLD_WINDOW = (-84.0, -58.0, 10.0, 45.0)  # the angular fold: the face and the skin under the jaw
_STRETCH = 2.1  # radial stretch of the muzzle between _R0 and _R1 (the nose tip, the chin); beyond, a shift
_R0 = 5.0
_R1 = 11.5
_MOUTH_LINE = -20.0  # the human mouth line's angle, raised by _RAISE
_RAISE = 16.0
# the fold's rate (new angle per old angle) above the mouth line (the nose drawn down to it) and below it (the
# lower jaw: its opening turns by this rate, at a radius the stretch made longer)
_FOLD_RATES = (0.30, 0.68)
_NARROW = 0.50  # the muzzle's width at its tip, lost as a fraction
_NARROW_JAW = 0.15  # and the lower jaw's, a little more
# the cranium
_FLATTEN = 0.65  # height above _CROWN_FROM kept
_CROWN_FROM = 6.0
_SLOPE = 0.45  # forehead pushed back per cm above _SLOPE_FROM
_SLOPE_FROM = 4.5
# the ears: base centre (human head, near the scalp vertex found there), axis, half-width, half-depth, height
_EAR_AT = (5.4, 12.0, 1.0)
_EAR_AXIS = (0.38, 1.0, -0.22)
_EAR_WIDTH = 3.6
_EAR_DEPTH = 2.0
_EAR_HOLLOW = 0.6  # the front half pressed back towards flat (a fraction of its depth)
_EAR_HEIGHT = 7.6
# the kit's human ears, pressed into the side of the head: what sticks out beyond _SIDE_X, around _SIDE_EAR
_SIDE_X = 7.5
_SIDE_EAR = (1.6, -0.4)  # (y, z)
_SIDE_PRESS = 0.8
# the eyes: rigid inside _EYE_RIGID of the eyeball's centre, blended out by _EYE_BLEND; slant and shift
_EYE_RIGID = 2.3
_EYE_BLEND = 5.2
_EYE_SLANT = 22.0
_EYE_SHIFT = (0.35, 0.25, 0.0)

FUR = (204, 84, 26)
"""The fox's orange-red fur (sRGB)."""
CREAM = (242, 232, 214)
"""Its muzzle, cheeks, chin and throat."""
BLACK = (22, 18, 16)
"""Its nose and lips."""
DARK = (46, 28, 20)
"""Its ear tips and eye rims."""


def _smoothstep(a: float | np.ndarray, b: float | np.ndarray, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - a) / (b - a), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _softplus(u: np.ndarray, width: float) -> np.ndarray:
    return width * np.logaddexp(0.0, u / width)


@dataclass(frozen=True)
class FoxAnchors:
    """The fixed points ``phi`` is built about, found on the human mean: each eyeball's centre (left, right)
    and each ear's base (a scalp vertex on the top-side of the head)."""

    eyes: np.ndarray  # (2, 3)
    ears: np.ndarray  # (2, 3)


def fox_anchors(rest: np.ndarray, parts: dict[str, tuple[int, int]]) -> FoxAnchors:
    """The anchors of the head ``rest`` (V, 3): the centres of the ``eyeball_left``/``_right`` parts' boxes and
    the vertices of ``head_and_neck`` nearest the ears' places (mirrored for the right ear)."""
    eyes = []
    for side in ("left", "right"):
        a, b = parts[f"eyeball_{side}"]
        ball = rest[a : b + 1]
        eyes.append((ball.min(axis=0) + ball.max(axis=0)) / 2.0)
    a, b = parts["head_and_neck"]
    scalp = rest[a : b + 1]
    ears = []
    for sign in (1.0, -1.0):
        at = np.array(_EAR_AT) * [sign, 1.0, 1.0]
        ears.append(scalp[int(np.argmin(np.linalg.norm(scalp - at, axis=1)))])
    return FoxAnchors(np.array(eyes), np.array(ears))


def _ear_frame(sign: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ear's axis and the two directions across it (its width, nearly x, and its depth, nearly z)."""
    u = np.array(_EAR_AXIS) * [sign, 1.0, 1.0]
    u /= np.linalg.norm(u)
    w1 = np.cross(u, [0.0, 0.0, 1.0])
    w1 /= np.linalg.norm(w1)
    w2 = np.cross(w1, u)
    return u, w1, w2


def _ear(p: np.ndarray, base: np.ndarray, sign: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An ear raised from the scalp about ``base``: each point's displacement (V, 3), how far up the ear it is
    (V,) (0 at the base, 1 at the tip) and its place across the ear's depth (V,) (in half-depths, > 0 in front).

    The skin inside an ellipse (half-width across the head, half-depth front to back) is lifted along the ear's
    axis into a cone, pointed at the top, rounded into the scalp at its edge, flattened from front to back and
    its front half pressed back, so that the ear is a triangle with an open face rather than a horn."""
    u, w1, w2 = _ear_frame(sign)
    q = p - base
    across, depth = q @ w1 / _EAR_WIDTH, q @ w2 / _EAR_DEPTH
    t = np.clip(np.sqrt(across**2 + depth**2 + 1e-8), 0.0, 1.0)
    up = (1.0 - t) * (1.0 - t**4) * _smoothstep(-2.5, -1.2, q @ u)  # the scalp, not the face below it
    front = _smoothstep(-0.2, 0.2, depth) * up
    disp = (_EAR_HEIGHT * up)[:, None] * u - (_EAR_HOLLOW * _EAR_DEPTH * depth * front)[:, None] * w2
    return disp, up, depth


def _window(theta: np.ndarray, w: tuple[float, float, float, float]) -> np.ndarray:
    """1 between a window's middle two angles, fading to 0 at its outer two."""
    return _smoothstep(w[0], w[1], theta) * (1.0 - _smoothstep(w[2], w[3], theta))


def _rotation_z(deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _head_warp(p: np.ndarray, anchors: FoxAnchors) -> np.ndarray:
    """The warp of the head but for the eyes: the muzzle, the cranium and the ears."""
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    hy, hz = HINGE_YZ
    u, v = z - hz, y - hy
    r = np.hypot(u, v)
    theta = np.degrees(np.arctan2(v, u))
    a_r, a_f = _window(theta, _STRETCH_WINDOW), _window(theta, _FOLD_WINDOW)
    # the radius: depends on r alone where the jaw turns, so a turn about the hinge stays a turn about it
    rho = r + a_r * (_STRETCH - 1.0) * (_softplus(r - _R0, 1.2) - _softplus(r - _R1, 1.2))
    # the angle: the mouth line raised, the nose drawn down to it and the lower jaw thinned, the rate changing
    # smoothly across the mouth line
    upper, lower = _FOLD_RATES
    du = theta - _MOUTH_LINE
    folded = _MOUTH_LINE + _RAISE + lower * du + (upper - lower) * (_softplus(du, 5.0) - _softplus(0.0, 5.0))
    reach = _smoothstep(0.5, 3.5, r) * (1.0 - _smoothstep(12.5, 17.0, r))  # not the hinge, not the neck
    theta2 = np.radians(theta + a_f * reach * (folded - theta))
    jaw = (1.0 - _smoothstep(-40.0, -15.0, theta)) * _smoothstep(4.0, 9.0, r)
    narrow = 1.0 - a_r * (_NARROW * _smoothstep(5.0, 12.0, r) + _NARROW_JAW * jaw)
    out = np.stack([x * narrow, hy + rho * np.sin(theta2), hz + rho * np.cos(theta2)], axis=1)
    # the cranium: flattened above the brows, the forehead sloping back into the muzzle
    yo = out[:, 1].copy()
    out[:, 1] -= (1.0 - _FLATTEN) * _softplus(yo - _CROWN_FROM, 1.0)
    out[:, 2] -= _SLOPE * _softplus(yo - _SLOPE_FROM, 1.0) * _smoothstep(2.0, 9.0, out[:, 2])
    # the human ears pressed flat, the fox's raised from where the scalp went
    near = 1.0 - _smoothstep(2.6, 4.2, np.hypot(y - _SIDE_EAR[0], z - _SIDE_EAR[1]))
    out_of_head = _softplus(np.abs(x) - _SIDE_X, 0.3)
    out[:, 0] -= np.sign(x) * _SIDE_PRESS * near * out_of_head
    squeeze = 0.5 * near * _smoothstep(0.0, 0.6, out_of_head)
    out[:, 1] -= squeeze * (y - _SIDE_EAR[0])
    out[:, 2] -= squeeze * (z - _SIDE_EAR[1])
    for base, sign in zip(anchors.ears, (1.0, -1.0), strict=True):
        out += _ear(p, base, sign)[0]
    return out


def fox_warp(points: np.ndarray, anchors: FoxAnchors) -> np.ndarray:
    """``phi``: where each point (V, 3) of the human head goes on the fox (a smooth function of position)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    warped = _head_warp(p, anchors)
    centres = _head_warp(anchors.eyes, anchors)
    out = warped.copy()
    for i, sign in enumerate((1.0, -1.0)):
        c = anchors.eyes[i]
        m = 1.0 - _smoothstep(_EYE_RIGID, _EYE_BLEND, np.linalg.norm(p - c, axis=1))
        rigid = centres[i] + np.array(_EYE_SHIFT) * [sign, 1.0, 1.0] + (p - c) @ _rotation_z(sign * _EYE_SLANT).T
        out += m[:, None] * (rigid - warped)
    return out


def jacobian(points: np.ndarray, anchors: FoxAnchors, step: float = 1e-3) -> np.ndarray:
    """The Jacobian of ``phi`` at each point, (V, 3, 3), by central differences (``step`` in cm)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    jac = np.empty((len(p), 3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = step
        jac[:, :, k] = (fox_warp(p + e, anchors) - fox_warp(p - e, anchors)) / (2.0 * step)
    return jac


def _polyline_distance(p: np.ndarray, pts: np.ndarray, closed: bool = False) -> np.ndarray:
    """Distance from points (V, 3) to the polyline through ``pts`` (n, 3), closed into a loop when asked."""
    ends = np.vstack([pts, pts[:1]]) if closed else pts
    d = np.full(len(p), np.inf)
    for a, b in zip(ends[:-1], ends[1:], strict=True):
        ab = b - a
        h = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(p - a - h[:, None] * ab, axis=1))
    return d


def fox_albedo(rest: np.ndarray, landmarks: np.ndarray, anchors: FoxAnchors) -> np.ndarray:
    """The fox's colours (V, 3) uint8 sRGB, painted over the human head ``rest`` by its 68 iBUG ``landmarks``:
    orange-red fur; cream below a line from the nose back under the eyes to the jaw's corner (muzzle, cheeks,
    chin) and down the front of the throat; a black nose and lips; dark eye rims and ear tips."""
    p = np.asarray(rest, dtype=np.float64).reshape(-1, 3)
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    lm = p[np.asarray(landmarks, dtype=np.int64)]
    tones = {"fur": FUR, "cream": CREAM, "black": BLACK, "dark": DARK}
    lin = {name: (np.array(c) / 255.0) ** 2.2 for name, c in tones.items()}
    col = np.broadcast_to(lin["fur"], p.shape).copy()

    def mix(amount: np.ndarray, name: str) -> None:
        col[:] = col + (lin[name] - col) * np.clip(amount, 0.0, 1.0)[:, None]

    ax = np.abs(x)
    line = np.minimum(
        np.interp(ax, [0.0, 1.5, 2.6, 4.5, 6.5], [-1.3, -1.2, -0.6, 0.4, 0.0]),  # the face, seen from the front
        np.interp(z, [-1.0, 3.0, 7.0], [-5.0, -1.5, 2.0]),  # the side of the head, back to the jaw's corner
    )
    cream = (1.0 - _smoothstep(line - 0.4, line + 0.4, y)) * _smoothstep(0.0, 3.0, z) * _smoothstep(-12.0, -9.0, y)
    throat = (1.0 - _smoothstep(-9.0, -6.0, y)) * _smoothstep(1.0, 4.5, z) * (1.0 - _smoothstep(2.5, 4.5, ax))
    mix(np.maximum(cream, throat), "cream")
    # the nose pad: the tip, the wings and the nostrils (from wing to wing over the tip and under it)
    nose = np.minimum(_polyline_distance(p, lm[[31, 32, 33, 34, 35]]), _polyline_distance(p, lm[[31, 30, 35]]))
    mix(1.0 - _smoothstep(0.9, 1.3, np.minimum(nose, np.linalg.norm(p - lm[30], axis=1) - 0.2)), "black")
    mix(1.0 - _smoothstep(0.3, 0.6, _polyline_distance(p, lm[60:68], closed=True)), "black")
    for eye in (lm[36:42], lm[42:48]):
        mix(0.85 * (1.0 - _smoothstep(0.2, 0.5, _polyline_distance(p, eye, closed=True))), "dark")
    for base, sign in zip(anchors.ears, (1.0, -1.0), strict=True):
        _, up, depth = _ear(p, base, sign)
        inside = _smoothstep(0.0, 0.6, depth) * _smoothstep(0.0, 0.25, up) * (1.0 - _smoothstep(0.4, 0.6, up))
        mix(0.8 * inside, "cream")
        mix(_smoothstep(0.5, 0.72, up), "dark")
    return np.round(np.clip(col, 0.0, 1.0) ** (1 / 2.2) * 255.0).astype(np.uint8)


def make_rig_fox(model: FaceModel) -> FaceModel:
    """The fox made from a rig model (a mesh face over every vertex of the shipped head): its mean is
    ``phi(mean)``, each component ``J d / s`` (``d`` the component's displacement ``s e``, ``J`` the Jacobian of
    ``phi`` at the vertex), with the same k and standard deviations, the rig's metadata (it renders with the rig's
    triangles and parts) and the fox's colours. It holds no rig weights: its shape is no longer the rig's
    neutral plus its shapes. Deterministic; about a fifth of a second."""
    from puppet.face.rig import load_rig

    rig_meta = (model.metadata or {}).get("rig")
    if not rig_meta:
        raise ValueError("make_rig_fox needs a model of the realistic head (metadata['rig'])")
    parts = {str(k): (int(v[0]), int(v[1])) for k, v in rig_meta["parts"].items()}
    rest = model.mean.reshape(-1, 3)
    anchors = fox_anchors(rest, parts)
    mean = fox_warp(rest, anchors)
    jac = jacobian(rest, anchors)
    disp = (model.components * model.stddev[:, None]).reshape(model.k, -1, 3)
    carried = np.einsum("vij,kvj->kvi", jac, disp)
    components = carried.reshape(model.k, -1) / model.stddev[:, None]
    meta = dict(model.metadata)
    meta.update(
        kind="mesh",
        name="fox",
        derived_from={"model_sha256": model.hash(), "source": "puppet.face.rig_fox.make_rig_fox"},
    )
    albedo = fox_albedo(rest, load_rig().landmark_vertices, anchors)
    return FaceModel(
        mean.ravel(), components, model.stddev.copy(), model.explained_variance_ratio.copy(), meta,
        model.limits.copy(), model.max_norm, albedo=albedo,
    )  # fmt: skip
