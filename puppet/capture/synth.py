"""A synthetic speech capture from an articulated face rig on the default 39-marker layout.

It stands in for real motion capture in tests, demos and benchmarks: the rig parameters that made every frame
are returned with the capture, so the face model can be checked against ground truth. The variances are set so
that, as on the paper's speech data, PCA of the head-stabilised markers gives jaw opening (with lip protrusion)
as component 1 and lateral jaw motion as component 2, each by a clear margin.

Rig parameters (per frame; all zero is the neutral face of :data:`puppet.layout.DEFAULT_LAYOUT`):

* ``jaw_open`` (degrees): rotation of the jaw about a lateral hinge axis near the ears (:data:`JAW_HINGE`), with
  a small forward glide of the condyle; chin, jaw line and lower lip follow it fully, the mouth corners and lower
  cheeks partially, the upper lip slightly.
* ``jaw_lateral`` (mm): sideways slide (+x, to the subject's left) of the same jaw-driven markers.
* ``lip_protrude`` (mm): the lips push forward in z and pucker narrower; negative values retract them.
* ``lip_spread`` (mm): the mouth corners move outward and slightly up and back, a smile-like spread.
* ``cheek`` (mm): cheek raise and puff.
* ``brow`` (mm): both brows raise.
* ``blink`` (0 open to 1 closed): the upper eyelid markers come down to the lower lids.
* ``head_pitch``, ``head_yaw``, ``head_roll`` (degrees, about x, y, z through the head centre, applied roll after
  yaw after pitch) and ``head_tx``, ``head_ty``, ``head_tz`` (mm): rigid head motion, applied last.

The rigid markers (forehead, temples, nose bridge and tip) move with the head only.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.signal import lfilter

from puppet.capture.capture import Capture
from puppet.capture.layout import DEFAULT_LAYOUT

FACE_PARAMS: tuple[str, ...] = (
    "jaw_open",
    "jaw_lateral",
    "lip_protrude",
    "lip_spread",
    "cheek",
    "brow",
    "blink",
)
"""Rig parameters that deform the face."""

HEAD_PARAMS: tuple[str, ...] = ("head_pitch", "head_yaw", "head_roll", "head_tx", "head_ty", "head_tz")
"""Rig parameters of the rigid head motion."""

PARAMS: tuple[str, ...] = FACE_PARAMS + HEAD_PARAMS
"""Every rig parameter, in the order :func:`synthesize` returns them."""

JAW_HINGE: np.ndarray = np.array([0.0, 2.0, 8.0])
"""A point on the jaw's lateral hinge axis (mm): just in front of the ear canal, behind and above the jaw."""

JAW_GLIDE_MM_PER_DEG = 0.35
"""Forward glide of the jaw-driven markers per degree of opening (the condyle slides forward as the jaw opens)."""

_LAYOUT = DEFAULT_LAYOUT
_M = _LAYOUT.n_markers


def _mirrored_weights(left: Mapping[str, float]) -> np.ndarray:
    """(M,) weights from left/midline names, copied to the right-hand mirrors."""
    w = np.zeros(_M)
    mirror = _LAYOUT.mirror_index()
    for name, value in left.items():
        i = _LAYOUT.index(name)
        w[i] = w[mirror[i]] = value
    return w


def _mirrored_offsets(left: Mapping[str, tuple[float, float, float]]) -> np.ndarray:
    """(M, 3) displacements from left/midline names, mirrored (x negated) to the right-hand markers."""
    d = np.zeros((_M, 3))
    mirror = _LAYOUT.mirror_index()
    for name, (dx, dy, dz) in left.items():
        i = _LAYOUT.index(name)
        d[i] = (dx, dy, dz)
        if mirror[i] != i:
            d[mirror[i]] = (-dx, dy, dz)
    return d


# How much each marker follows the jaw (linear blend between the neutral and the jaw-rotated position).
_JAW_W = _mirrored_weights(
    {
        "CHIN": 1.0,
        "CHIN_UPPER": 1.0,
        "JAW_L": 1.0,
        "LIP_LOWER_C": 1.0,
        "LIP_LOWER_L1": 1.0,
        "LIP_LOWER_L2": 0.9,
        "MOUTH_CORNER_L": 0.5,
        "CHEEK_LOW_L": 0.45,
        "CHEEK_L": 0.08,
        "LIP_UPPER_C": 0.12,
        "LIP_UPPER_L1": 0.12,
        "LIP_UPPER_L2": 0.15,
    }
)
_LATERAL_W = _JAW_W.copy()

# Displacement (mm) per unit of each linear parameter.
_OFFSETS: dict[str, np.ndarray] = {
    "lip_protrude": _mirrored_offsets(
        {
            "LIP_UPPER_C": (0.0, 0.15, 1.0),
            "LIP_UPPER_L1": (-0.25, 0.15, 1.0),
            "LIP_UPPER_L2": (-0.5, 0.1, 0.85),
            "LIP_LOWER_C": (0.0, -0.15, 1.0),
            "LIP_LOWER_L1": (-0.25, -0.15, 1.0),
            "LIP_LOWER_L2": (-0.5, -0.1, 0.85),
            "MOUTH_CORNER_L": (-0.8, 0.0, 0.5),
            "CHIN_UPPER": (0.0, 0.0, 0.2),
        }
    ),
    "lip_spread": _mirrored_offsets(
        {
            "MOUTH_CORNER_L": (1.0, 0.35, -0.3),
            "LIP_UPPER_L2": (0.5, 0.25, -0.15),
            "LIP_LOWER_L2": (0.5, 0.15, -0.15),
            "LIP_UPPER_L1": (0.2, 0.05, -0.05),
            "LIP_LOWER_L1": (0.2, 0.0, -0.05),
            "CHEEK_LOW_L": (0.3, 0.3, 0.0),
            "CHEEK_L": (0.0, 0.15, 0.05),
        }
    ),
    "cheek": _mirrored_offsets(
        {
            "CHEEK_L": (0.3, 0.8, 0.6),
            "CHEEK_LOW_L": (0.4, 0.4, 0.8),
            "EYE_LOWER_L": (0.0, 0.3, 0.1),
        }
    ),
    "brow": _mirrored_offsets(
        {
            "BROW_IN_L": (0.0, 0.8, 0.1),
            "BROW_MID_L": (0.0, 1.0, 0.1),
            "BROW_OUT_L": (0.0, 0.8, 0.05),
            "EYE_UPPER_L": (0.0, 0.25, 0.0),
        }
    ),
    "blink": _mirrored_offsets(
        {
            "EYE_UPPER_L": (0.0, -10.5, 0.5),
        }
    ),
}


def _as_arrays(params: Mapping[str, np.ndarray | float]) -> tuple[dict[str, np.ndarray], int]:
    unknown = set(params) - set(PARAMS)
    if unknown:
        raise KeyError(f"unknown rig parameters: {', '.join(sorted(unknown))}; known are {', '.join(PARAMS)}")
    arrays = {k: np.atleast_1d(np.asarray(v, dtype=np.float64)) for k, v in params.items()}
    if any(a.ndim != 1 for a in arrays.values()):
        raise ValueError("rig parameters must be scalars or 1-D arrays")
    n = max((len(a) for a in arrays.values()), default=1)
    if any(len(a) not in (1, n) for a in arrays.values()):
        raise ValueError("rig parameter arrays must all have one length (or be scalars)")
    return arrays, n


def _rotation(pitch: np.ndarray, yaw: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations Rz(roll) @ Ry(yaw) @ Rx(pitch) from angles in degrees."""
    p, y, r = (np.radians(a) for a in (pitch, yaw, roll))
    cp, sp, cy, sy, cr, sr = np.cos(p), np.sin(p), np.cos(y), np.sin(y), np.cos(r), np.sin(r)
    one, zero = np.ones_like(p), np.zeros_like(p)
    rx = np.stack([one, zero, zero, zero, cp, -sp, zero, sp, cp], -1).reshape(-1, 3, 3)
    ry = np.stack([cy, zero, sy, zero, one, zero, -sy, zero, cy], -1).reshape(-1, 3, 3)
    rz = np.stack([cr, -sr, zero, sr, cr, zero, zero, zero, one], -1).reshape(-1, 3, 3)
    return rz @ ry @ rx


def deform(params: Mapping[str, np.ndarray | float], head: bool = True) -> np.ndarray:
    """Marker positions (N, 39, 3) in mm for N frames of rig parameters (missing parameters are zero).

    With ``head=False`` the head parameters are ignored, giving the head-stabilised face.
    """
    p, n = _as_arrays(params)

    def get(name: str) -> np.ndarray:
        return np.broadcast_to(p.get(name, np.zeros(1)), (n,))

    pts = np.broadcast_to(_LAYOUT.neutral, (n, _M, 3)).copy()
    for name, offsets in _OFFSETS.items():
        pts += get(name)[:, None, None] * offsets[None]
    theta = np.radians(get("jaw_open"))[:, None]
    rel_y = pts[..., 1] - JAW_HINGE[1]
    rel_z = pts[..., 2] - JAW_HINGE[2]
    c, s = np.cos(theta), np.sin(theta)
    jaw = np.zeros_like(pts)
    jaw[..., 1] = rel_y * c - rel_z * s - rel_y
    jaw[..., 2] = rel_y * s + rel_z * c - rel_z + JAW_GLIDE_MM_PER_DEG * get("jaw_open")[:, None]
    pts += _JAW_W[None, :, None] * jaw
    pts[..., 0] += _LATERAL_W[None, :] * get("jaw_lateral")[:, None]
    if head:
        rot = _rotation(get("head_pitch"), get("head_yaw"), get("head_roll"))
        shift = np.stack([get("head_tx"), get("head_ty"), get("head_tz")], axis=-1)
        pts = np.einsum("nij,nmj->nmi", rot, pts) + shift[:, None, :]
    return pts


def pose(params: Mapping[str, float], head: bool = False) -> np.ndarray:
    """The (39, 3) marker positions in mm of one rig pose, without head motion unless ``head`` is true.

    ``params`` maps rig parameter names (see the module docstring) to values; missing ones are zero, unknown
    names raise ``KeyError``.
    """
    p, n = _as_arrays(params)
    if n != 1:
        raise ValueError("pose takes one value per parameter; use deform for sequences")
    return deform(p, head=head)[0]


def _ou(rng: np.random.Generator, n: int, rate: float, tau: float, sigma: float) -> np.ndarray:
    """A stationary Ornstein-Uhlenbeck process (time constant ``tau`` s, standard deviation ``sigma``)."""
    a = float(np.exp(-1.0 / (rate * tau)))
    e = rng.standard_normal(n)
    b = sigma * np.sqrt(1.0 - a * a)
    e[0] *= sigma / b
    return lfilter([b], [1.0, -a], e)


def _add_pulse(out: np.ndarray, t: np.ndarray, centre: float, width: float, amp: float) -> None:
    """Add a raised-cosine pulse of peak ``amp`` and full width ``width`` seconds centred at ``centre``."""
    lo, hi = np.searchsorted(t, [centre - width / 2, centre + width / 2])
    if hi > lo:
        out[lo:hi] += amp * 0.5 * (1.0 + np.cos(2.0 * np.pi * (t[lo:hi] - centre) / width))


def _speech(rng: np.random.Generator, n: int, rate: float) -> dict[str, np.ndarray]:
    """Face rig parameters for a speech-like performance: phrases of syllables, pauses, brows and blinks."""
    t = np.arange(n) / rate
    duration = n / rate
    opening = np.zeros(n)  # jaw pulses (degrees)
    rounding = np.zeros(n)  # rounded (+) / spread (-) vowel pulses
    cur = float(rng.uniform(0.0, 0.5))
    while cur < duration:
        for _ in range(int(rng.integers(3, 13))):
            syl = 1.0 / rng.uniform(3.8, 5.2)  # 4-5 syllables a second
            amp = float(np.clip(rng.gamma(4.0, 1.5), 1.0, 16.0))
            u = rng.random()
            if u < 0.3:
                rho = rng.uniform(0.5, 1.0)
            elif u < 0.7:
                rho = -rng.uniform(0.3, 1.0)
            else:
                rho = rng.normal(0.0, 0.15)
            _add_pulse(opening, t, cur + syl / 2, 1.15 * syl, amp)
            _add_pulse(rounding, t, cur + syl / 2, 1.15 * syl, float(rho) * min(1.0, amp / 6.0))
            cur += syl
        cur += rng.uniform(0.25, 1.0) if rng.random() < 0.75 else rng.uniform(1.2, 3.0)

    brow = _ou(rng, n, rate, 1.0, 0.2)
    cur = float(rng.exponential(6.0))
    while cur < duration:
        width = rng.uniform(0.6, 1.6)
        amp = rng.uniform(2.0, 5.0)
        # a raised cosine with a plateau: the sum of two overlapping pulses, normalised to the peak
        _add_pulse(brow, t, cur, width, amp / 1.5)
        _add_pulse(brow, t, cur + width / 3, width, amp / 1.5)
        cur += width + rng.exponential(6.0)

    blink = np.zeros(n)
    cur = float(rng.uniform(0.5, 4.0))
    while cur < duration:
        _add_pulse(blink, t, cur, rng.uniform(0.2, 0.35), rng.uniform(0.85, 1.0))
        cur += rng.uniform(2.0, 6.0)

    jaw_open = 1.0 + opening + _ou(rng, n, rate, 0.3, 0.3)
    lip_protrude = 0.3 * opening + 2.5 * rounding + _ou(rng, n, rate, 0.5, 0.3)
    lip_spread = -1.8 * rounding + _ou(rng, n, rate, 0.5, 0.3)
    jaw_lateral = 6.0 * np.tanh(_ou(rng, n, rate, 0.7, 2.3) / 6.0)  # soft-limited to +-6 mm
    cheek = 0.35 * lip_spread + _ou(rng, n, rate, 1.5, 0.4)
    return {
        "jaw_open": jaw_open,
        "jaw_lateral": jaw_lateral,
        "lip_protrude": lip_protrude,
        "lip_spread": lip_spread,
        "cheek": cheek,
        "brow": brow,
        "blink": np.clip(blink, 0.0, 1.0),
    }


def _head(rng: np.random.Generator, n: int, rate: float) -> dict[str, np.ndarray]:
    """Slow rigid head drift: a few degrees and a few millimetres."""
    return {
        "head_pitch": _ou(rng, n, rate, 3.0, 1.5),
        "head_yaw": _ou(rng, n, rate, 3.0, 2.0),
        "head_roll": _ou(rng, n, rate, 3.0, 1.0),
        "head_tx": _ou(rng, n, rate, 4.0, 2.0),
        "head_ty": _ou(rng, n, rate, 4.0, 2.0),
        "head_tz": _ou(rng, n, rate, 4.0, 2.0),
    }


_LONG_GAP_MARKERS = tuple(n for n in _LAYOUT.names if n.startswith(("LIP_", "MOUTH_CORNER", "CHEEK")))


def dropout_counts(n_frames: int) -> tuple[int, int, int]:
    """How many (single-frame, short 3-10 frame, long 30-60 frame) dropouts :func:`synthesize` places."""
    return n_frames // 100, n_frames // 250, min(2, n_frames // 1000)


def _dropouts(rng: np.random.Generator, n: int) -> list[tuple[int, int, int]]:
    """Non-overlapping (marker, start, length) gaps, none touching the first or last frame or another gap."""
    mask = np.zeros((n, _M), dtype=bool)
    gaps: list[tuple[int, int, int]] = []
    n_single, n_short, n_long = dropout_counts(n)
    long_pool = _LAYOUT.indices(_LONG_GAP_MARKERS)
    plan = [(long_pool, 30, 60)] * n_long + [(np.arange(_M), 3, 10)] * n_short + [(np.arange(_M), 1, 1)] * n_single
    for pool, lo, hi in plan:
        length = int(rng.integers(lo, hi + 1))
        if n - length < 2:
            continue
        for _ in range(100):
            m = int(rng.choice(pool))
            start = int(rng.integers(1, n - length))
            if not mask[start - 1 : start + length + 1, m].any():
                mask[start : start + length, m] = True
                gaps.append((m, start, length))
                break
    return sorted(gaps, key=lambda g: (g[1], g[0]))


def synthesize(
    n_frames: int = 2000,
    rate: float = 15.0,
    seed: int = 0,
    noise_mm: float = 0.1,
    dropouts: bool = True,
    head_motion: bool = True,
) -> tuple[Capture, dict[str, np.ndarray]]:
    """A deterministic synthetic speech capture on the default layout, with the rig parameters that made it.

    Returns the :class:`Capture` (mm, ``rate`` fps) and a dict of (n_frames,) arrays for every name in
    :data:`PARAMS` (head parameters are zero without ``head_motion``). Gaussian noise of ``noise_mm`` is added to
    every coordinate. With ``dropouts`` the markers go missing (NaN) in :func:`dropout_counts` non-overlapping
    gaps: single frames, 3-10 frame gaps, and for 1000 frames or more one or two 30-60 frame gaps on a lip or
    cheek marker; no gap touches the first or last frame, and ``meta["dropouts"]`` lists them as
    ``[name, start, length]``. The rig, head, noise and dropouts draw on separate streams of ``seed``, so
    switching one off leaves the others unchanged.
    """
    n_frames = int(n_frames)
    if n_frames < 1:
        raise ValueError(f"n_frames must be at least 1, got {n_frames}")
    rate = float(rate)
    if not np.isfinite(rate) or rate <= 0:
        raise ValueError(f"rate must be positive, got {rate}")
    if not noise_mm >= 0:
        raise ValueError(f"noise_mm must be non-negative, got {noise_mm}")
    rig_rng, head_rng, noise_rng, drop_rng = (
        np.random.default_rng(s) for s in np.random.SeedSequence(int(seed)).spawn(4)
    )
    params = _speech(rig_rng, n_frames, rate)
    head = _head(head_rng, n_frames, rate)
    if not head_motion:
        head = {k: np.zeros(n_frames) for k in head}
    params.update(head)
    frames = deform(params, head=head_motion)
    if noise_mm > 0:
        frames += noise_rng.normal(0.0, noise_mm, frames.shape)
    gaps = _dropouts(drop_rng, n_frames) if dropouts else []
    for m, start, length in gaps:
        frames[start : start + length, m] = np.nan
    meta = {
        "synthetic": True,
        "seed": int(seed),
        "generator": "puppet.capture.synth",
        "noise_mm": float(noise_mm),
        "head_motion": bool(head_motion),
        "dropouts": [[_LAYOUT.names[m], start, length] for m, start, length in gaps],
    }
    capture = Capture(frames=frames, names=list(_LAYOUT.names), rate=rate, units="mm", meta=meta)
    return capture, {k: params[k] for k in PARAMS}
