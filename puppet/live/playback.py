"""Playback of a coefficient track (a capture's scores, a take) at its own rate, stepped by the caller's time.

The window and the rendered video both step a :class:`Playback`, so a video shows what the window would. While it
plays, the coefficients between two capture frames are interpolated cubically in time (Catmull-Rom, which passes
through every frame: the paper's in-between frames), so a 15 fps capture moves in every frame of a 60 Hz display.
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
    interpolate: bool = True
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
        """The coefficients at the playback time: the frame itself when paused or stepped, else the cubic
        in-between of the frames around the time."""
        if not self.n_frames:
            return np.zeros(self.scores.shape[1], np.float32)
        u = self._t * self.rate - self.frame
        if not (self.interpolate and self.playing) or u <= 1e-6 or self.n_frames < 2:
            return self.scores[self.frame]
        return catmull_rom(self.scores, self.frame, min(u, 1.0))


def catmull_rom(track: np.ndarray, i: int, u: float) -> np.ndarray:
    """The point a fraction ``u`` of the way from frame ``i`` to frame ``i + 1`` of ``track`` (N, k) on the
    Catmull-Rom spline through the frames; past either end the track is continued in a straight line (a
    capture's last frame does not lead back into its first)."""
    n = len(track)

    def at(j: int) -> np.ndarray:
        if j < 0:
            return 2.0 * track[0].astype(np.float64) - track[min(1, n - 1)]
        if j >= n:
            return 2.0 * track[n - 1].astype(np.float64) - track[max(n - 2, 0)]
        return track[j]

    p0, p1, p2, p3 = (at(j).astype(np.float64) for j in (i - 1, i, i + 1, i + 2))
    u2, u3 = u * u, u * u * u
    out = 0.5 * (2 * p1 + (p2 - p0) * u + (2 * p0 - 5 * p1 + 4 * p2 - p3) * u2 + (3 * p1 - p0 - 3 * p2 + p3) * u3)
    return out.astype(np.float32)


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
