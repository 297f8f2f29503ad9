"""A take on a fixed frame grid, and the check that a take and a face model belong together.

Fixed-rate formats (TRC, C3D, video) need frames on ``t0 + i / rate``; a take recorded live may be off it.
"""

from __future__ import annotations

import numpy as np

from puppet.face.model import FaceModel
from puppet.takes.take import Take

_UNIFORM_TOLERANCE = 1e-3
"""A take is on its frame grid when every time is within this fraction of a period of ``t0 + i / rate``."""


def check_model(take: Take, model: FaceModel) -> None:
    """Raise ValueError when ``take`` was not made with ``model``: a different number of components, or a
    recorded ``model_sha256`` that is neither the model's hash nor the hash of the model it was derived from (a
    new face or a retargeted mesh drives with the same coefficients), since the export would be garbage."""
    if take.k != model.k:
        raise ValueError(f"the take has {take.k} coefficients a frame but the face model has {model.k} components")
    recorded = take.metadata.get("model_sha256")
    made_from = (model.metadata.get("derived_from") or {}).get("model_sha256")
    if recorded and str(recorded) not in (model.hash(), made_from):
        raise ValueError(
            f"the take was recorded with face model {recorded} but this model is {model.hash()}; "
            "export it with the model it was made with (--model MODEL.npz)"
        )


def is_uniform(take: Take, rate: float | None = None) -> bool:
    """True when the take's times lie on the grid ``t0 + i / rate`` (default: the take's rate), within a
    thousandth of a period, so its frames can be written as they are to a fixed-rate format."""
    rate = take.rate if rate is None else float(rate)
    if take.n_frames <= 1:
        return True
    grid = take.times[0] + np.arange(take.n_frames) / rate
    return bool(np.max(np.abs(take.times - grid)) <= _UNIFORM_TOLERANCE / rate)


def sample_take(take: Take, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """The take resampled at ``fps``: times ``t0 + i / fps`` over its duration (float64) and the coefficients
    linearly interpolated between its frames ((n, k) float32), as a fixed-rate video or capture needs."""
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    if take.n_frames == 0:
        raise ValueError("the take has no frames")
    n = max(1, int(round(take.duration * fps)))
    t = take.times[0] + np.arange(n) / fps
    src = take.times
    if take.n_frames == 1:
        return t, np.repeat(take.coeffs, n, axis=0)
    t_in = np.clip(t, src[0], src[-1])
    hi = np.clip(np.searchsorted(src, t_in, side="right"), 1, take.n_frames - 1)
    lo = hi - 1
    span = src[hi] - src[lo]
    w = np.divide(t_in - src[lo], span, out=np.zeros_like(t_in), where=span > 0)[:, None]
    c = take.coeffs.astype(np.float64)
    return t, ((1.0 - w) * c[lo] + w * c[hi]).astype(np.float32)


def frames_at(take: Take, fps: float | None) -> tuple[np.ndarray, np.ndarray, float]:
    """(times, coeffs, fps) on a fixed grid: the take's own frames when they are on the grid of ``fps``
    (default: the take's rate), else the take sampled at that rate."""
    rate = take.rate if fps is None else float(fps)
    if is_uniform(take, rate):
        times = take.times[0] + np.arange(take.n_frames) / rate
        return times, take.coeffs, rate
    times, coeffs = sample_take(take, rate)
    return times, coeffs, rate
