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


@dataclass(frozen=True)
class ControlReading:
    """One mapped control of a device as the panel lists it: its name, what it moves, and its value now."""

    control: str
    target: str
    value: float  # the control's latest value (NaN until it has sent one); a button: 1 down (or latched), 0 up
    button: bool = False

    @property
    def label(self) -> str:
        return f"{self.control} -> {self.target}"

    @property
    def reading(self) -> str:
        if self.button:
            return "on" if self.value >= 0.5 else "off"
        return "--" if self.value != self.value else f"{self.value:.2f}"


def target_label(target: str) -> str:
    """A mapping's target as the panel names it: ``pc3`` -> ``PC3``, ``pose:smile`` -> ``pose smile``."""
    if target.startswith("pose:"):
        return f"pose {target[5:]}"
    return target.upper() if target.startswith("pc") else target


def mapped_controls(mapping, mapping_state, device: str) -> list[ControlReading]:
    """The controls ``mapping`` maps for ``device`` (entries that name another device left out), in the file's
    order, one per control (an x/y entry gives two), with the values the running ``mapping_state``
    (a :class:`puppet.live.evaluator.MappingState`, read only) holds for them."""
    chans = getattr(mapping_state, "chans", ())
    where = {(id(ch.entry), ch.j): c for c, ch in enumerate(chans)}
    raw = getattr(mapping_state, "raw", ())
    out = []
    for e in mapping.entries:
        if e.device is not None and not (e.device == device or e.device in device):
            continue
        for j, (control, target) in enumerate(zip(e.controls, e.targets, strict=False)):
            c = where.get((id(e), j))
            if c is None:
                value = float("nan")
            elif e.button is not None:
                held = mapping_state.latched if e.button == "toggle" else mapping_state.pressed
                value = 1.0 if held[c] else 0.0
            else:
                value = float(raw[c]) if c < len(raw) else float("nan")
            out.append(ControlReading(control, target_label(target), value, e.button is not None))
    return out
