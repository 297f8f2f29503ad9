"""Playback of a coefficient track (a capture's scores, a take) at its own rate, stepped by the caller's time.

The window and the rendered video both step a :class:`Playback`, so a video shows what the window would.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Playback:
    """Playback of a coefficient track (the capture's scores) at its own frame rate, driven by the caller's dt."""

    scores: np.ndarray  # (N, k) float32
    rate: float
    frame: int = 0
    playing: bool = False
    loop: bool = True
    _t: float = 0.0

    @property
    def n_frames(self) -> int:
        return int(self.scores.shape[0])

    @property
    def time(self) -> float:
        return self.frame / self.rate

    def tick(self, dt: float) -> None:
        """Advance by ``dt`` seconds while playing (frame = floor of time times rate, wrapping when looping)."""
        if not self.playing or self.n_frames == 0:
            return
        self._t += dt
        f = int(np.floor(self._t * self.rate + 1e-9))
        if f >= self.n_frames:
            if self.loop:
                self._t -= self.n_frames / self.rate
                f %= self.n_frames
            else:
                f = self.n_frames - 1
                self.playing = False
        self.frame = f

    def seek(self, frame: int) -> None:
        """Go to a frame (clipped to the track), keeping the play state."""
        self.frame = int(np.clip(frame, 0, max(self.n_frames - 1, 0)))
        self._t = self.frame / self.rate

    def step(self, n: int) -> None:
        """Step ``n`` frames (negative goes back) and pause, as a frame-by-frame review does."""
        self.playing = False
        self.seek(self.frame + n)

    def current(self) -> np.ndarray:
        return self.scores[self.frame] if self.n_frames else np.zeros(self.scores.shape[1], np.float32)


def playback_frames(scores: np.ndarray, rate: float, fps: float, seconds: float | None = None) -> np.ndarray:
    """The coefficients a window at ``fps`` shows while playing ``scores`` (at ``rate``) for ``seconds``
    (default: the whole capture once), frame by frame as :class:`Playback` steps."""
    n_src = len(scores)
    total = seconds if seconds is not None else n_src / rate
    n = max(1, int(round(total * fps)))
    pb = Playback(np.asarray(scores, dtype=np.float32), rate, playing=True)
    out = np.empty((n, scores.shape[1]), dtype=np.float32)
    for i in range(n):
        out[i] = pb.current()
        pb.tick(1.0 / fps)
    return out
