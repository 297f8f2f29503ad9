"""The frame loop: events in, coefficients out, at a fixed rate, the same every time for the same events.

Each frame drains the events that arrived up to its time, applies them (the latest value of a continuous
control, every edge of a button, the sum of an encoder's steps), evaluates the mapping with the fixed frame
period and clamps the result into the valid space. Time comes from an injected clock and the frame period is
fixed, so replaying a timestamped event log gives bit-identical coefficients. An event whose value is NaN or
infinite is dropped (counted per device), so the frame is the one the other events give. No GL or device import
lives here.

A frame is a few microseconds of Python: events whose controls each drive one plain channel are written straight
into the mapping's raw values (by the mapping's steady compiled frame itself, on the scalar path), and the
mapping's compiled frame (:mod:`puppet.live.evaluator`) clamps and hands out the float32 coefficients itself; the
general way (status events, buttons, encoders, controls driving several channels, a non-finite value) takes the
same events to the same values. The frame's events are kept for the latency figures as they were given (a list
as it is: not to be changed afterwards; any other iterable as a tuple).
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
from puppet.live.evaluator import Limits, MappingState
from puppet.live.mapping import Mapping

_F32 = np.float32

LATENCY_FRAMES = 20_000
"""Latency figures cover the most recent frames only, so a long session's memory stays bounded."""


_SLACK = 1e-12
"""How far past a step's time an event still counts for that step; so a step runs only once the clock is past it
by as much, when every event that can count for it has arrived (events are stamped no later than they arrive).
Otherwise a display frame that falls right on a step's time would run it before an event stamped a hair later,
and the take would depend on the display rate."""

MAX_RATE = 240.0
MAX_CATCH_UP = 0.25
"""Seconds the engine catches up at most after a stall; older steps are skipped and counted as late."""


LATENCY_EVENTS = 200_000
"""And at most this many events' latencies, so that a frame of hundreds of events cannot hold much memory."""


@dataclass
class FrameStats:
    """Per-frame figures: how many events a frame used and how late they were (event time to frame time), the
    latencies over the most recent :data:`LATENCY_FRAMES` frames and at most :data:`LATENCY_EVENTS` events (a
    sixteenth more between trims), and the non-finite values dropped: ``nonfinite`` events per device,
    ``nonfinite_coefficients`` coefficients the mapping produced non-finite and replaced by the base."""

    chunks: deque = field(default_factory=lambda: deque(maxlen=LATENCY_FRAMES))
    events: int = 0
    frames: int = 0
    late_frames: int = 0
    nonfinite: dict[str, int] = field(default_factory=dict)
    nonfinite_coefficients: int = 0
    next_trim: int = LATENCY_EVENTS
    """The event count at which :meth:`trim` runs next."""

    def add(self, ran: float, events: Sequence) -> None:
        """Record one frame's events: the time it ran and the events themselves (kept by reference; their
        times are read when the latencies are asked for, off the frame loop)."""
        self.chunks.append((ran, events, self.events))
        self.events += len(events)
        if self.events > self.next_trim:
            self.trim()

    def trim(self) -> None:
        """Forget the oldest frames beyond :data:`LATENCY_EVENTS` events (in one go, now and then; each frame
        notes how many events came before it, so what is held is a subtraction)."""
        chunks = self.chunks
        while len(chunks) > 1 and self.events - chunks[0][2] > LATENCY_EVENTS:
            chunks.popleft()
        self.next_trim = chunks[0][2] + LATENCY_EVENTS + LATENCY_EVENTS // 16

    @property
    def latencies(self) -> np.ndarray:
        """Every event's latency in seconds (the time its frame ran minus its own), in arrival order."""
        if not self.chunks:
            return np.zeros(0)
        return np.concatenate(
            [
                np.maximum(ran - np.array([ev.t for ev in evs], dtype=np.float64), 0.0)
                for ran, evs, _ in self.chunks
            ]
        )

    def summary(self) -> dict[str, float]:
        """Median, p99 and max latency in milliseconds, and the counts (the non-finite ones when there were)."""
        out: dict[str, float] = {"frames": self.frames, "events": self.events, "late_frames": self.late_frames}
        if self.nonfinite:
            out["nonfinite_events"] = sum(self.nonfinite.values())
        if self.nonfinite_coefficients:
            out["nonfinite_coefficients"] = self.nonfinite_coefficients
        if not self.chunks:
            return out
        lat = self.latencies * 1000.0
        out.update(median_ms=float(np.median(lat)), p99_ms=float(np.percentile(lat, 99)), max_ms=float(lat.max()))
        return out


class Engine:
    """A fixed-rate evaluator of a mapping on a face model.

    ``step(events, t)`` is the pure core: it applies ``events`` and returns the frame's coefficients (float32,
    clamped). ``base`` (k,) is what undriven components show (zero: the mean face). ``path`` chooses how the
    mapping is compiled (see :class:`~puppet.live.evaluator.MappingState`; by default by its size), ``native``
    whether its steady frame may run compiled (the same values bit for bit, faster). ``stats`` holds the
    latencies and the non-finite values dropped (``stats.nonfinite``, per device) or replaced
    (``stats.nonfinite_coefficients``), for a status line to show.
    """

    def __init__(
        self,
        model: FaceModel,
        mapping: Mapping,
        rate: float = 60.0,
        clamp: bool = True,
        poses: dict[str, np.ndarray] | None = None,
        path: str = "auto",
        native: bool = True,
    ) -> None:
        if not 1.0 <= rate <= MAX_RATE:
            raise UsageError(f"the engine's frame rate must be between 1 and {MAX_RATE:g} Hz, got {rate:g}")
        self.model = model
        self.mapping = mapping
        self.rate = float(rate)
        self.period = 1.0 / self.rate
        self.clamp = clamp
        self.state = state = MappingState(mapping, model.k, poses, path=path, native=native)
        state.prepare(self.period)
        self.driven = mapping.driven_components(model.k)
        self.base = np.zeros(model.k)
        self.stats = FrameStats()
        self.status: dict[str, float] = {}
        self._last_events: dict[str, object] = {}
        self._scanned: tuple | None = None
        self.coefficients = np.zeros(model.k, dtype=np.float32)
        self._limits = Limits.of(model.limits, model.max_norm)
        state.on_replaced = self._replaced
        self._next_t: float | None = None
        self._pending: list = []

    @property
    def base(self) -> np.ndarray:
        """(k,) what undriven components show (zero: the mean face), and what replaces a coefficient the
        mapping produced non-finite. Read-only: assign a new vector to change it."""
        return self._base

    @base.setter
    def base(self, value: np.ndarray) -> None:
        b = np.array(value, dtype=np.float64).reshape(self.model.k)
        b.flags.writeable = False
        self._base = b
        self._base_any = bool(b.any())
        self._plain = self._clamp and not self._base_any
        self.state.fallback = b

    def _replaced(self, count: int) -> None:
        self.stats.nonfinite_coefficients += count

    @property
    def last_events(self) -> dict[str, object]:
        """The last event (other than a status, with a finite value) each device sent, for the status line:
        worked out from the frames' events when asked, so that the frame loop does not pay for it."""
        chunks = self.stats.chunks
        if chunks and chunks[-1] is not self._scanned:
            found: dict[str, object] = {}
            for chunk in reversed(chunks):  # the frames since the last look, newest first
                if chunk is self._scanned:
                    break
                for ev in reversed(chunk[1]):
                    if ev.device not in found and ev.control != STATUS and ev.value - ev.value == 0.0:
                        found[ev.device] = ev
            self._scanned = chunks[-1]
            found.update((d, ev) for d, ev in self._last_events.items() if d not in found)
            self._last_events = found
        return self._last_events

    @property
    def last_values(self) -> dict[tuple[str, str], float]:
        """``(device, control) -> value`` of the last event each device sent (what the status line shows)."""
        return {(dev, ev.control): ev.value for dev, ev in self.last_events.items()}

    def step(self, events: Iterable, t: float, now: float | None = None) -> np.ndarray:
        """One frame at time ``t``: apply ``events`` (ControlEvent-like: device, control, value, t, kind) in
        order and return the clamped (k,) float32 coefficients. ``now`` is the clock's reading when the frame
        really ran (the latency figures use it; the coefficients never do). Events with a non-finite value are
        dropped (counted per device in ``stats.nonfinite``), as if they had never been sent. The events are kept
        for the latency figures: a list or tuple as it is (so not to be changed afterwards), else a copy."""
        if type(events) is not list and type(events) is not tuple:
            events = tuple(events)
        state = self.state
        stats = self.stats
        if self._plain:  # clamped, on a zero base: the mapping's own frame does it all
            lim = self._limits
            model = self.model
            if lim.source is not model.limits or lim.max_norm != model.max_norm or state._dt != self.period:
                lim = self._refresh()
            if events:
                fused = state.frame_events
                if fused is not None:
                    c = fused(events, lim)
                    if c is None:  # not the fast way: nothing was changed
                        self._feed(events)
                        c = state._impl.run(lim)
                else:
                    if not state.feed_events_fast(events):
                        self._feed(events)
                    c = state._impl.run(lim)
            else:
                c = state._impl.run(lim)
        else:
            if events and not state.feed_events_fast(events):
                self._feed(events)
            vals = state.values(self.period)
            if self._base_any:
                vals = np.where(self.driven, vals, self._base)
            c = np.asarray(self.model.clamp(np.asarray(vals, dtype=np.float64)) if self._clamp else vals, _F32)
        if events:
            stats.chunks.append((t if now is None else now, events, stats.events))  # stats.add, written out
            stats.events += len(events)
            if stats.events > stats.next_trim:
                stats.trim()
        self.coefficients = c
        stats.frames += 1
        return c

    def _refresh(self) -> Limits:
        """The model's valid space as the frame reads it (again, after ``set_limits``), the period prepared."""
        model = self.model
        self._limits = lim = Limits.of(model.limits, model.max_norm)
        self.state.prepare(self.period)
        return lim

    @property
    def clamp(self) -> bool:
        """Whether frames are clamped into the model's valid space."""
        return self._clamp

    @clamp.setter
    def clamp(self, on: bool) -> None:
        self._clamp = bool(on)
        self._plain = self._clamp and not getattr(self, "_base_any", False)

    def _feed(self, events: Sequence) -> None:
        """The general way into the mapping: drop non-finite values, then every status event, button edge and
        encoder step in order, then the latest value of each continuous control."""
        if not all(ev.value - ev.value == 0.0 for ev in events):
            bad = self.stats.nonfinite
            keep = []
            for ev in events:
                if ev.value - ev.value == 0.0:
                    keep.append(ev)
                else:
                    bad[ev.device] = bad.get(ev.device, 0) + 1
            events = keep
        state = self.state
        latest: dict[tuple[str, str], float] = {}
        for ev in events:  # the latest value of each control, in the order of those last values
            if ev.kind == "continuous":
                key = (ev.device, ev.control)
                latest.pop(key, None)
                latest[key] = ev.value
        if len(latest) < len(events):  # status events, button edges and encoder steps, in order
            for ev in events:
                if ev.control == STATUS:
                    self.status[ev.device] = ev.value
                elif ev.kind != "continuous":
                    state.feed(ev.device, ev.control, ev.value, ev.kind)
        if latest:
            state.feed_latest(latest)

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

    def advance(
        self, events: Iterable, now: float, catch_up: float | None = MAX_CATCH_UP
    ) -> list[tuple[float, np.ndarray, list]]:
        """Advance the engine's clock to ``now`` (seconds on the devices' clock): one step per period that has
        come due since the last, several in a slow frame and none in a fast one, each taking the events stamped
        up to its time (later ones wait for their step). Filters therefore always see the true period, whatever
        calls this and how often. Returns the steps made, ``(t, coefficients, events it used)``. More than
        ``catch_up`` seconds behind (:data:`MAX_CATCH_UP`, for a display), the missed steps are skipped (counted
        as late) rather than rushed; with None every step is made, however late (a recording loses no frame)."""
        self._pending.extend(events)
        if self._next_t is None:
            self._next_t = now
        if catch_up is not None and now - self._next_t > catch_up:
            missed = int((now - self._next_t) / self.period)
            self.stats.late_frames += missed
            self._next_t += missed * self.period
        steps = []
        pending = self._pending
        while self._next_t + _SLACK <= now:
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
        steps are made from one period after the start, every one of them: after a stall the missed steps are
        made at once (late, on their own times), so a headless recording has no gap in its frame clock."""
        start = clock()
        self._next_t = start + self.period
        end = None if seconds is None else start + seconds + 1e-9
        while end is None or self._next_t <= end:
            now = clock()
            if now < self._next_t + _SLACK:
                if now < self._next_t:
                    sleep(self._next_t - now)
                now = max(clock(), self._next_t + _SLACK)
            if end is not None:
                now = min(now, end)
            for t, c, used in self.advance(drain(), now, catch_up=None):
                if on_frame is not None and on_frame(t, c, used) is False:
                    return self.stats
        return self.stats
