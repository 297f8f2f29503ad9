"""The studio's record button as plain data: count-in, recording, and the take stack it records into.

``R`` arms a count-in of a few beats, then every frame's coefficients are recorded until ``R`` again. Over an
existing take a recording is an overdub pass: only the components the active mapping drives are taken from it,
inside the punch range when one is set, and the last pass can be undone. A ``sink`` (the crash-safe journal)
receives every frame as it is recorded, so a crash loses nothing that reached it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from puppet.takes.overdub import PassStack
from puppet.takes.take import Take

COUNT_IN_BEATS = 3
BEAT_SECONDS = 0.5


@dataclass
class StudioRecorder:
    """Records coefficient frames into takes; ``state`` is ``"idle"``, ``"countin"`` or ``"recording"``."""

    k: int
    metadata: dict = field(default_factory=dict)
    count_in: int = COUNT_IN_BEATS
    beat: float = BEAT_SECONDS
    sink_factory: Callable[[dict], object] | None = None  # makes a journal for a new recording
    state: str = "idle"
    stack: PassStack | None = None
    punch: tuple[float, float] | None = None
    mask: np.ndarray | None = None
    _left: float = 0.0
    _times: list[float] = field(default_factory=list)
    _frames: list[np.ndarray] = field(default_factory=list)
    _events: list = field(default_factory=list)
    _t: float = 0.0
    _sink: object | None = None
    slate: str = ""

    @property
    def take(self) -> Take | None:
        """The take as it stands (every pass applied), or None before the first recording."""
        return self.stack.current if self.stack is not None else None

    @property
    def overdubbing(self) -> bool:
        return self.stack is not None

    def beats_left(self) -> int:
        """Beats of the count-in still to go (for the status line)."""
        return int(np.ceil(self._left / self.beat)) if self.state == "countin" else 0

    def toggle(self, mask: np.ndarray | None = None) -> Take | None:
        """``R``: arm the count-in when idle, stop when counting in or recording (returns the new take)."""
        if self.state == "idle":
            self.mask = None if mask is None else np.asarray(mask, dtype=bool)
            self.state = "countin" if self.count_in > 0 else "recording"
            self._left = self.count_in * self.beat
            self._times, self._frames, self._events = [], [], []
            self._t = 0.0
            return None
        if self.state == "countin":
            self.state = "idle"
            return None
        return self.stop()

    def tick(self, dt: float, take_time: float | None, coeffs: np.ndarray, events: list | None = None) -> bool:
        """Advance one frame: count in, or record ``coeffs`` at ``take_time`` (the time in the take underneath;
        None on a fresh take: time since the recording began). True when a recording just started."""
        if self.state == "countin":
            self._left -= dt
            if self._left <= 0:
                self.state = "recording"
                if self.sink_factory is not None:
                    self._sink = self.sink_factory(dict(self.metadata))
                    self.slate = str(getattr(self._sink, "metadata", {}).get("slate", "")) or self.slate
                return True
            return False
        if self.state != "recording":
            return False
        t = self._t if take_time is None or not self.overdubbing else float(take_time)
        self._t += dt
        c = np.asarray(coeffs, dtype=np.float32).copy()
        self._times.append(t)
        self._frames.append(c)
        if events:
            self._events.extend(events)
        if self._sink is not None:
            self._sink.write_frame(t, c)
            for ev in events or ():
                self._sink.write_event(ev)
        return False

    def stop(self) -> Take | None:
        """End the recording: a first take starts the stack, a later one is laid over it as a pass."""
        self.state = "idle"
        if self._sink is not None:
            self._sink.close()
            self._sink = None
        if not self._frames:
            return None
        meta = dict(self.metadata)
        if self.slate:
            meta["slate"] = self.slate
        if "rate" not in meta and len(self._times) > 1:
            meta["rate"] = float((len(self._times) - 1) / max(self._times[-1] - self._times[0], 1e-9))
        new = Take(np.array(self._times), np.stack(self._frames), list(self._events), meta)
        if self.stack is None:
            self.stack = PassStack(new)
        else:
            mask = self.mask if self.mask is not None and self.mask.any() else np.ones(self.k, bool)
            self.stack.record(new, mask, self.punch)
        return self.take

    def undo_pass(self) -> bool:
        """Drop the last overdub pass (the first take itself stays)."""
        return self.stack is not None and self.stack.undo() is not None
