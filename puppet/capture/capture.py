"""The in-memory motion capture: marker trajectories over time.

Every reader produces a :class:`Capture` and every writer consumes one, so the face model, the cleaning steps and
the CLI never care which file format a capture came from.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from puppet.errors import FacepuppetError, name_list


class CaptureError(FacepuppetError, ValueError):
    """A capture file could not be read; the message names the file and, where known, the line."""

    def __init__(self, path: str | Path | None, message: str, line: int | None = None) -> None:
        self.path = None if path is None else str(path)
        self.reason = message
        super().__init__(message, file=self.path or "<capture>", line=line)


@dataclass
class Capture:
    """Marker positions over time.

    ``frames`` is (N, M, 3) float64 with NaN where a marker is missing in a frame; ``names`` holds the M marker
    names; ``rate`` is frames per second and ``units`` the length unit of the coordinates (``"mm"`` by default).
    ``source`` is the file the capture was read from, if any.
    """

    frames: np.ndarray
    names: list[str]
    rate: float
    units: str = "mm"
    start_time: float = 0.0
    source: str | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.frames = np.asarray(self.frames, dtype=np.float64)
        if self.frames.ndim != 3 or self.frames.shape[2] != 3:
            raise ValueError(f"frames must be (N, M, 3), got {self.frames.shape}")
        self.names = [str(n) for n in self.names]
        if len(self.names) != self.frames.shape[1]:
            raise ValueError(f"{len(self.names)} names for {self.frames.shape[1]} markers")
        if len(set(self.names)) != len(self.names):
            dup = sorted({n for n in self.names if self.names.count(n) > 1})
            raise ValueError(f"duplicate marker names: {name_list(dup)}")
        self.rate = float(self.rate)
        if not np.isfinite(self.rate) or self.rate <= 0:
            raise ValueError(f"frame rate must be positive, got {self.rate}")

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def n_markers(self) -> int:
        return int(self.frames.shape[1])

    @property
    def times(self) -> np.ndarray:
        """Time of each frame in seconds, from ``start_time`` at the frame rate."""
        return self.start_time + np.arange(self.n_frames) / self.rate

    @property
    def missing(self) -> np.ndarray:
        """(N, M) bool: True where a marker has no position in a frame."""
        return ~np.isfinite(self.frames).all(axis=2)

    def flat(self) -> np.ndarray:
        """Frames as an (N, 3M) matrix laid out ``x1 y1 z1 x2 ...``, the paper's 117 numbers a frame."""
        return self.frames.reshape(self.n_frames, -1)

    def index(self, name: str) -> int:
        """Index of a marker by name (``KeyError`` listing the names when it is absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no marker {name!r}; markers are {name_list(self.names, 12)}") from None

    def copy(self, **changes) -> Capture:
        """A copy with its own frame array, optionally with fields replaced (``frames`` given are used as they
        are, the capture's own not copied)."""
        fields = dict(
            frames=changes.pop("frames") if "frames" in changes else self.frames.copy(),
            names=list(self.names),
            rate=self.rate,
            units=self.units,
            start_time=self.start_time,
            source=self.source,
            meta=dict(self.meta),
        )
        fields.update(changes)
        return Capture(**fields)
