"""The frame loop: events in, coefficients out, at a fixed rate, the same every time for the same events.

Each frame drains the events that arrived up to its time, applies them (the latest value of a continuous
control, every edge of a button, the sum of an encoder's steps), evaluates the mapping with the fixed frame
period and clamps the result into the valid space. Time comes from an injected clock and the frame period is
fixed, so replaying a timestamped event log gives bit-identical coefficients. No GL or device import lives here.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from devices.events import STATUS
from puppet.errors import UsageError
from puppet.face.model import FaceModel
from puppet.live.evaluator import MappingState
from puppet.live.mapping import Mapping

LATENCY_FRAMES = 20_000
"""Latency figures cover the most recent frames only, so a long session's memory stays bounded."""


MAX_RATE = 240.0
MAX_CATCH_UP = 0.25
"""Seconds the engine catches up at most after a stall; older steps are skipped and counted as late."""


@dataclass
class FrameStats:
    """Per-frame figures: how many events a frame used and how late they were (event time to frame time), the
    latencies over the most recent :data:`LATENCY_FRAMES` frames."""

    chunks: deque = field(default_factory=lambda: deque(maxlen=LATENCY_FRAMES))
    events: int = 0
    frames: int = 0
    late_frames: int = 0

    def add(self, ran: float, stamps: list[float]) -> None:
        """Record one frame's events: the time it ran and each event's time (latencies are worked out when
        asked for, off the frame loop)."""
        self.chunks.append((ran, stamps))
        self.events += len(stamps)

    @property
    def latencies(self) -> np.ndarray:
        """Every event's latency in seconds (the time its frame ran minus its own), in arrival order."""
        if not self.chunks:
            return np.zeros(0)
        return np.concatenate([np.maximum(ran - np.asarray(st), 0.0) for ran, st in self.chunks])

    def summary(self) -> dict[str, float]:
        """Median, p99 and max latency in milliseconds, and the counts."""
        if not self.chunks:
            return {"frames": self.frames, "events": self.events, "late_frames": self.late_frames}
        lat = self.latencies * 1000.0
        return {
            "frames": self.frames,
            "events": self.events,
            "late_frames": self.late_frames,
            "median_ms": float(np.median(lat)),
            "p99_ms": float(np.percentile(lat, 99)),
            "max_ms": float(lat.max()),
        }


class Engine:
    """A fixed-rate evaluator of a mapping on a face model.

    ``step(events, t)`` is the pure core: it applies ``events`` and returns the frame's coefficients (float32,
    clamped). ``base`` (k,) is what undriven components show (zero: the mean face).
    """

    def __init__(
        self,
        model: FaceModel,
        mapping: Mapping,
        rate: float = 60.0,
        clamp: bool = True,
        poses: dict[str, np.ndarray] | None = None,
    ) -> None:
        if not 1.0 <= rate <= MAX_RATE:
            raise UsageError(f"the engine's frame rate must be between 1 and {MAX_RATE:g} Hz, got {rate:g}")
        self.model = model
        self.mapping = mapping
        self.rate = float(rate)
        self.period = 1.0 / self.rate
        self.clamp = clamp
        self.state = MappingState(mapping, model.k, poses)
        self.driven = mapping.driven_components(model.k)
        self.base = np.zeros(model.k)
        self.stats = FrameStats()
        self.status: dict[str, float] = {}
        self.last_values: dict[tuple[str, str], float] = {}
        self.coefficients = np.zeros(model.k, dtype=np.float32)
        self._next_t: float | None = None
        self._pending: list = []

    def step(self, events: Iterable, t: float, now: float | None = None) -> np.ndarray:
        """One frame at time ``t``: apply ``events`` (ControlEvent-like: device, control, value, t, kind) in
        order and return the clamped (k,) float32 coefficients. ``now`` is the clock's reading when the frame
        really ran (the latency figures use it; the coefficients never do)."""
        ran = t if now is None else now
        events = events if isinstance(events, list) else list(events)
        state = self.state
        # the common case in one pass: the latest value of each continuous control
        latest = {(ev.device, ev.control): ev.value for ev in events if ev.kind == "continuous"}
        if len(latest) < len(events):  # status events, button edges and encoder steps, in order
            for ev in events:
                if ev.control == STATUS:
                    self.status[ev.device] = ev.value
                elif ev.kind != "continuous":
                    self.last_values[(ev.device, ev.control)] = ev.value
                    state.feed(ev.device, ev.control, ev.value, ev.kind)
        if latest:
            self.last_values.update(latest)
            state.feed_latest(latest)
        if events:
            self.stats.add(ran, [ev.t for ev in events])
        mapped = self.state.evaluate(self.period)
        c = np.where(self.driven, mapped, self.base) if self.base.any() else mapped
        if self.clamp:
            c = self.model.clamp(c)
        self.coefficients = c.astype(np.float32)
        self.stats.frames += 1
        return self.coefficients

    def replay(self, events: Sequence, t0: float | None = None, seconds: float | None = None) -> np.ndarray:
        """Run the frames a timestamped event list spans (or ``seconds`` of them) and return (F, k) coefficients.

        Frame ``i`` is at ``t0 + (i + 1) / rate`` and takes the events stamped up to it; the result depends on
        the events alone, never on how fast this machine is.
        """
        evs = sorted(events, key=lambda e: e.t)
        if t0 is None:
            t0 = evs[0].t if evs else 0.0
        end = (t0 + seconds) if seconds is not None else (evs[-1].t if evs else t0)
        n_frames = max(1, int(np.ceil((end - t0) * self.rate - 1e-9)))
        out = np.empty((n_frames, self.model.k), dtype=np.float32)
        j = 0
        for i in range(n_frames):
            t = t0 + (i + 1) * self.period
            batch = []
            while j < len(evs) and evs[j].t <= t + 1e-12:
                batch.append(evs[j])
                j += 1
            out[i] = self.step(batch, t)
        return out

    def advance(self, events: Iterable, now: float) -> list[tuple[float, np.ndarray, list]]:
        """Advance the engine's clock to ``now`` (seconds on the devices' clock): one step per period that has
        come due since the last, several in a slow frame and none in a fast one, each taking the events stamped
        up to its time (later ones wait for their step). Filters therefore always see the true period, whatever
        calls this and how often. Returns the steps made, ``(t, coefficients, events it used)``. More than
        :data:`MAX_CATCH_UP` behind, the missed steps are skipped (counted as late) rather than rushed."""
        self._pending.extend(events)
        if self._next_t is None:
            self._next_t = now
        if now - self._next_t > MAX_CATCH_UP:
            missed = int((now - self._next_t) / self.period)
            self.stats.late_frames += missed
            self._next_t += missed * self.period
        steps = []
        pending = self._pending
        while self._next_t <= now + 1e-12:
            t = self._next_t
            if pending and pending[-1].t > t + 1e-12:
                due = [ev for ev in pending if ev.t <= t + 1e-12]
                self._pending = pending = [ev for ev in pending if ev.t > t + 1e-12]
            else:
                due, pending = pending, []
                self._pending = pending
            if now - t > self.period:
                self.stats.late_frames += 1
            steps.append((t, self.step(due, t, now), due))
            self._next_t = t + self.period
        return steps

    def run(
        self,
        drain: Callable[[], list],
        seconds: float | None = None,
        on_frame: Callable[[float, np.ndarray, list], bool | None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> FrameStats:
        """The headless loop: sleep until the next step is due, then :meth:`advance` to the clock and hand each
        step to ``on_frame(t, coefficients, events used)`` (which may return False to stop). ``seconds`` of
        steps are made from one period after the start."""
        start = clock()
        self._next_t = start + self.period
        end = None if seconds is None else start + seconds + 1e-9
        while end is None or self._next_t <= end:
            now = clock()
            if now < self._next_t:
                sleep(self._next_t - now)
                now = max(clock(), self._next_t)
            if end is not None:
                now = min(now, end)
            for t, c, used in self.advance(drain(), now):
                if on_frame is not None and on_frame(t, c, used) is False:
                    return self.stats
        return self.stats
