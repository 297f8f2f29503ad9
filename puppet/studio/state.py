"""What the studio window shows, as plain data: playback of the capture, slider overrides, the valid-space clamp.

The window only turns events into calls on :class:`StudioState` and draws what it says, so playback and the
sliders are tested without a display, and a frame's coefficients depend on the injected time steps alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from puppet.face.model import FaceModel
from puppet.live.playback import Playback


@dataclass
class StudioState:
    """The coefficients on screen: playback, overridden per component by the sliders, then clamped."""

    model: FaceModel
    playback: Playback
    overrides: np.ndarray = field(init=False)  # (k,) NaN where the component follows playback
    at_mean: bool = False
    clamp: bool = True
    live: np.ndarray | None = None  # (k,) from the devices' mapping, where ``live_mask`` says it drives
    live_mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.overrides = np.full(self.model.k, np.nan, dtype=np.float32)

    @property
    def k(self) -> int:
        return self.model.k

    @property
    def limits(self) -> np.ndarray:
        return self.model.limits

    def raw(self) -> np.ndarray:
        """Coefficients before the clamp: zero at the mean, else playback; then the devices' values for the
        components the mapping drives; then the sliders' overrides."""
        if self.at_mean:
            base = np.zeros(self.k, dtype=np.float32)
        else:
            base = np.asarray(self.playback.current(), dtype=np.float32).copy()
        if self.live is not None and self.live_mask is not None:
            base[self.live_mask] = self.live[self.live_mask]
        held = ~np.isnan(self.overrides)
        base[held] = self.overrides[held]
        return base

    def coefficients(self) -> np.ndarray:
        """The (k,) float32 coefficients to draw this frame, inside the valid space when ``clamp`` is on."""
        c = self.raw()
        return self.model.clamp(c).astype(np.float32) if self.clamp else c

    def set_slider(self, i: int, value: float) -> None:
        """Hold component ``i`` at ``value`` sigma (limited to the slider's range, the component's limit)."""
        lim = float(self.limits[i])
        self.overrides[i] = np.float32(np.clip(value, -lim, lim))

    def release(self, i: int | None = None) -> None:
        """Let component ``i`` (or every component) follow playback again."""
        if i is None:
            self.overrides[:] = np.nan
        else:
            self.overrides[i] = np.nan

    def reset_to_mean(self) -> None:
        """Show the mean face: every coefficient zero, playback paused, the overrides released."""
        self.playback.playing = False
        self.release()
        self.at_mean = True

    def toggle_play(self) -> None:
        self.playback.playing = not self.playback.playing
        if self.playback.playing:
            self.at_mean = False

    def step(self, n: int) -> None:
        self.at_mean = False
        self.playback.step(n)

    def home(self) -> None:
        self.at_mean = False
        self.playback.seek(0)

    def tick(self, dt: float) -> None:
        self.playback.tick(dt)
