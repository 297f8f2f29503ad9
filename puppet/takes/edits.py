"""Edits of a take: trim, retime, resample, smooth, blend, and a take made from poses; pure numpy and scipy.

Every edit returns a new :class:`~puppet.take.Take` and leaves its input alone. The result keeps the take's
identity (model hash, mapping, devices, slate, notes) and appends ``{"op": ..., ...}`` to ``metadata["edits"]``;
the recording's figures (``summary``, ``recovery``) are dropped, since they describe frames that changed.
Events are kept as the record of what was played, moved with the frames by trim and retime; after an edit the
frames, not a re-run of the events, are the take.

Interpolation is in coefficient space, which is linear: a straight or spline path between two faces in the
valid space is a path of faces (a linear blend of two valid faces stays valid, both limits being convex).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from puppet.takes.take import Take

METHODS = ("linear", "cubic")


def _edited(take: Take, op: str, **params) -> dict:
    meta = {key: v for key, v in take.metadata.items() if key not in ("summary", "recovery")}
    meta["edits"] = [*take.metadata.get("edits", []), {"op": op, **params}]
    meta["k"] = take.k
    return meta


def _need_frames(take: Take, n: int, what: str) -> None:
    if take.n_frames < n:
        raise ValueError(f"{what} needs a take of at least {n} frames, this one has {take.n_frames}")


def _grid(t0: float, t1: float, rate: float) -> np.ndarray:
    """``t0 + i / rate`` up to ``t1`` (inclusive within a millionth of a period)."""
    n = int(math.floor((t1 - t0) * rate + 1e-6)) + 1
    return t0 + np.arange(max(n, 1)) / rate


def _interpolate(times: np.ndarray, values: np.ndarray, at: np.ndarray, method: str) -> np.ndarray:
    """``values`` (N, k) at ``times`` sampled at ``at``, linearly or by a not-a-knot cubic spline, as float64;
    outside ``times`` the end values are held."""
    if method not in METHODS:
        raise ValueError(f"unknown interpolation {method!r}; use one of {', '.join(METHODS)}")
    v = np.asarray(values, dtype=np.float64)
    if len(times) == 1:
        return np.repeat(v[:1], len(at), axis=0)
    x = np.clip(at, times[0], times[-1])
    if method == "cubic" and len(times) >= 3:
        from scipy.interpolate import CubicSpline

        return CubicSpline(times, v, axis=0, bc_type="not-a-knot")(x)
    # linear (and cubic through two points, which is the same line): the segment each sample falls in
    j = np.clip(np.searchsorted(times, x, side="right") - 1, 0, len(times) - 2)
    t_lo, t_hi = times[j], times[j + 1]
    w = ((x - t_lo) / (t_hi - t_lo))[:, None]
    out = (1.0 - w) * v[j] + w * v[j + 1]
    exact = x == t_lo  # a sample on a frame is that frame, bit for bit
    out[exact] = v[j[exact]]
    return out


def trim(take: Take, start: float | None = None, end: float | None = None) -> Take:
    """The frames with ``start <= t < end`` (seconds on the take's timeline; None: its first / past its last),
    moved so that ``start`` becomes time 0; events in the same range move with them."""
    lo = -math.inf if start is None else float(start)
    hi = math.inf if end is None else float(end)
    if not lo < hi:
        raise ValueError(f"trim: the start ({start}) must come before the end ({end})")
    keep = (take.times >= lo) & (take.times < hi)
    if not keep.any():
        raise ValueError(
            f"trim {start}:{end} keeps no frame of a take spanning {take.times[0]:.3f}..{take.times[-1]:.3f} s"
        )
    shift = 0.0 if start is None else lo
    events = [_shifted(ev, -shift) for ev in take.events if lo <= ev.t < hi]
    meta = _edited(take, "trim", start=start, end=end)
    return Take(take.times[keep] - shift, take.coeffs[keep], events, meta)


def _shifted(ev, dt: float = 0.0, scale: float = 1.0):
    return type(ev)(ev.device, ev.control, ev.value, ev.t * scale + dt, ev.kind)


def retime(
    take: Take,
    factor: float | None = None,
    new_duration: float | None = None,
    keep_rate: bool = True,
    method: str = "linear",
) -> Take:
    """Stretch time by ``factor`` (2: twice as long, half speed) or to ``new_duration`` seconds; with
    ``keep_rate`` the result is resampled back onto the take's frame rate, else the frames keep their values
    and the rate becomes ``rate / factor``."""
    if (factor is None) == (new_duration is None):
        raise ValueError("retime: give a factor or a new duration, not both")
    if new_duration is not None:
        if new_duration <= 0 or take.duration <= 0:
            raise ValueError(f"retime: the new duration must be positive, got {new_duration}")
        factor = float(new_duration) / take.duration
    factor = float(factor)
    if not factor > 0 or not math.isfinite(factor):
        raise ValueError(f"retime: the factor must be a positive number, got {factor}")
    rate = take.rate
    meta = _edited(take, "retime", factor=factor, keep_rate=keep_rate, method=method)
    meta["rate"] = rate / factor
    events = [_shifted(ev, scale=factor) for ev in take.events]
    stretched = Take(take.times * factor, take.coeffs.copy(), events, meta)
    if not keep_rate:
        return stretched
    out = resample(stretched, rate, method)
    out.metadata["edits"] = meta["edits"]  # one edit, not a retime and a resample
    return out


def resample(take: Take, rate: float, method: str = "linear") -> Take:
    """The take at ``rate`` frames a second from its first frame to its last, interpolated linearly or with a
    cubic spline (the in-between frames of keyframe animation). A frame that lands on an original one is that
    frame exactly (linear), so doubling the rate and halving it again gives back the original take."""
    rate = float(rate)
    if not rate > 0:
        raise ValueError(f"resample: the rate must be positive, got {rate}")
    _need_frames(take, 1, "resample")
    at = _grid(float(take.times[0]), float(take.times[-1]), rate)
    values = _interpolate(take.times, take.coeffs, at, method)
    meta = _edited(take, "resample", rate=rate, method=method, from_rate=take.rate)
    meta["rate"] = rate
    return Take(at, values.astype(np.float32), list(take.events), meta)


def smooth(take: Take, cutoff_hz: float, method: str = "butterworth", order: int = 2) -> Take:
    """Low-pass the coefficients at ``cutoff_hz``: a zero-phase Butterworth (forward and backward, so no lag;
    ``order`` per pass) or a Gaussian with its half-power point at the cutoff. Assumes evenly spaced frames."""
    rate = take.rate
    cutoff = float(cutoff_hz)
    if not 0 < cutoff < rate / 2:
        raise ValueError(f"smooth: the cutoff must be between 0 and {rate / 2:g} Hz (half the frame rate)")
    x = take.coeffs.astype(np.float64)
    if method == "butterworth":
        from scipy.signal import butter, sosfiltfilt

        _need_frames(take, 2, "smooth")
        sos = butter(order, cutoff / (rate / 2), btype="low", output="sos")
        padlen = min(3 * (2 * len(sos) + 1), take.n_frames - 1)
        y = sosfiltfilt(sos, x, axis=0, padlen=padlen)
    elif method == "gaussian":
        from scipy.ndimage import gaussian_filter1d

        sigma = math.sqrt(math.log(2.0)) / (2 * math.pi * cutoff) * rate  # in frames
        y = gaussian_filter1d(x, sigma, axis=0, mode="nearest")
    else:
        raise ValueError(f"smooth: unknown method {method!r}; use butterworth or gaussian")
    meta = _edited(take, "smooth", cutoff_hz=cutoff, method=method, order=order)
    return Take(take.times.copy(), y.astype(np.float32), list(take.events), meta)


def _ramp(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def blend(
    a: Take,
    b: Take,
    weight: float | None = None,
    crossfade: float | None = None,
    at: float | None = None,
    method: str = "linear",
) -> Take:
    """Mix ``b`` into ``a`` on ``a``'s frames (``b`` resampled onto ``a``'s times, its ends held):
    ``(1 - w) a + w b`` with a fixed ``weight`` (default 0.5), or, with ``crossfade`` seconds, ``w`` easing
    from 0 to ``weight`` (default 1) over that long, centred on ``at`` (default: the middle of ``a``), so the
    result starts as ``a`` and ends as ``b``."""
    if a.k != b.k:
        raise ValueError(f"blend: the takes have {a.k} and {b.k} coefficients a frame")
    _need_frames(a, 1, "blend")
    _need_frames(b, 1, "blend")
    bv = _interpolate(b.times, b.coeffs, a.times, method)
    av = a.coeffs.astype(np.float64)
    if crossfade is None:
        w = np.full(a.n_frames, 0.5 if weight is None else float(weight))
    else:
        if crossfade < 0:
            raise ValueError(f"blend: the crossfade must not be negative, got {crossfade}")
        top = 1.0 if weight is None else float(weight)
        mid = (a.times[0] + a.times[-1]) / 2 if at is None else float(at)
        lo = mid - crossfade / 2
        w = top * (_ramp((a.times - lo) / crossfade) if crossfade > 0 else (a.times >= mid).astype(float))
    w = w[:, None]
    out = (1.0 - w) * av + w * bv
    meta = _edited(a, "blend", other=b.slate or None, weight=weight, crossfade=crossfade, at=at)
    return Take(a.times.copy(), out.astype(np.float32), list(a.events), meta)


def from_poses(
    poses: Sequence[tuple[float, Sequence[float] | np.ndarray]], rate: float = 60.0, method: str = "cubic"
) -> Take:
    """A take through ``poses`` set at times (seconds), at ``rate`` frames a second from the first pose to the
    last, the frames in between interpolated (``cubic``: a smooth spline, the paper's in-betweens; ``linear``).
    Every pose on the frame grid (the first always) is a frame exactly."""
    if not poses:
        raise ValueError("from_poses: give at least one (time, coefficients) pose")
    items = sorted(((float(t), np.asarray(c, dtype=np.float32).ravel()) for t, c in poses), key=lambda p: p[0])
    times = np.array([t for t, _ in items])
    if np.any(np.diff(times) <= 0):
        raise ValueError("from_poses: two poses share a time")
    k = len(items[0][1])
    if any(len(c) != k for _, c in items):
        raise ValueError("from_poses: every pose needs the same number of coefficients")
    values = np.stack([c for _, c in items])
    at = _grid(float(times[0]), float(times[-1]), float(rate))
    out = _interpolate(times, values, at, method)
    meta = {
        "rate": float(rate),
        "k": k,
        "slate": "",
        "edits": [{"op": "from_poses", "poses": len(items), "method": method}],
    }
    return Take(at, out.astype(np.float32), [], meta)
