"""A capture of rig weights over time: an ARKit performance (Live Link Face, plain weight CSVs).

Where a marker :class:`~puppet.capture.capture.Capture` holds positions, a :class:`WeightCapture` holds each
frame's blendshape weights (0..1) by name, and the head and eye rotations the capture has. It becomes geometry
only through a rig (:mod:`puppet.face.rig`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class WeightCapture:
    """Blendshape weights over time.

    ``weights`` (N, R) float64, NaN where a frame lacks a value; ``names`` the R weight names as the file spells
    them (ARKit's ``JawOpen``, ``EyeBlinkLeft``, ...); ``rate`` frames a second; ``times`` (N,) seconds from the
    first frame (from the file's timecodes where it has them); ``head`` (N, 3) yaw, pitch, roll in radians and
    ``eyes`` (N, 6) left yaw, pitch, roll then right, or None when the capture has none.
    """

    weights: np.ndarray
    names: list[str]
    rate: float
    times: np.ndarray | None = None
    head: np.ndarray | None = None
    eyes: np.ndarray | None = None
    source: str | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.weights = np.asarray(self.weights, dtype=np.float64)
        if self.weights.ndim != 2:
            raise ValueError(f"weights must be (N, R), got {self.weights.shape}")
        self.names = [str(n) for n in self.names]
        if len(self.names) != self.weights.shape[1]:
            raise ValueError(f"{len(self.names)} names for {self.weights.shape[1]} weights")
        self.rate = float(self.rate)
        if not np.isfinite(self.rate) or self.rate <= 0:
            raise ValueError(f"frame rate must be positive, got {self.rate}")
        n = self.weights.shape[0]
        if self.times is None:
            self.times = np.arange(n) / self.rate
        self.times = np.asarray(self.times, dtype=np.float64)
        for name in ("head", "eyes"):
            v = getattr(self, name)
            if v is not None:
                v = np.asarray(v, dtype=np.float64)
                if v.shape[0] != n:
                    raise ValueError(f"{name} has {v.shape[0]} rows for {n} frames")
                setattr(self, name, v)

    @property
    def n_frames(self) -> int:
        return int(self.weights.shape[0])

    def column(self, name: str) -> np.ndarray:
        """One weight's track by name (``KeyError`` listing the names when it is absent)."""
        try:
            return self.weights[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"no weight {name!r}; weights are {', '.join(self.names)}") from None
