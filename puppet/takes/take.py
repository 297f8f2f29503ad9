"""A take: one recorded performance, as coefficient frames over time with the control events that made them.

This module holds the in-memory :class:`Take` that the recorder, the edits and the exports share. How a take is
stored on disk while recording (crash-safe) and afterwards lives in :mod:`puppet.journal`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

TAKE_VERSION = 1


@dataclass
class Take:
    """Frames of coefficients in sigma, ``coeffs`` (N, k) float32, at ``times`` (N,) float64 seconds from the
    take's start; ``events`` the raw control events (device, control, value, t, kind) recorded with them; and
    ``metadata``: the face model's hash, the mapping, the devices, the frame rate, a slate name and notes."""

    times: np.ndarray
    coeffs: np.ndarray
    events: list = field(default_factory=list)
    metadata: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.times = np.asarray(self.times, dtype=np.float64).ravel()
        self.coeffs = np.atleast_2d(np.asarray(self.coeffs, dtype=np.float32))
        if self.coeffs.size == 0:
            self.coeffs = self.coeffs.reshape(0, int(self.metadata.get("k", 0)))
        if len(self.times) != len(self.coeffs):
            raise ValueError(f"{len(self.times)} times for {len(self.coeffs)} frames")

    @property
    def n_frames(self) -> int:
        return int(len(self.times))

    @property
    def k(self) -> int:
        return int(self.coeffs.shape[1])

    @property
    def rate(self) -> float:
        """The take's frame rate: from its metadata, else from the median spacing of its times."""
        r = self.metadata.get("rate")
        if r:
            return float(r)
        if self.n_frames > 1:
            return float(1.0 / np.median(np.diff(self.times)))
        return 60.0

    @property
    def duration(self) -> float:
        """Seconds from the first frame to one period after the last."""
        return float(self.times[-1] - self.times[0] + 1.0 / self.rate) if self.n_frames else 0.0

    @property
    def slate(self) -> str:
        return str(self.metadata.get("slate", ""))

    def copy(self) -> Take:
        return Take(self.times.copy(), self.coeffs.copy(), list(self.events), dict(self.metadata))
