"""The one recorder: what the studio window and ``facepuppet record`` both use to make a take.

A :class:`Recorder` takes each frame after the events it used, puts both on the take's one timeline, writes them
to the crash-safe journal as they come (a crash loses nothing that reached it) and keeps them for the finished
:class:`~puppet.takes.take.Take`. :func:`record` is the headless loop around it (the engine on its own clock);
:class:`PassRecorder` is the window's record button around it (count-in, takes, overdub passes).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from devices.events import ControlEvent
from puppet.takes.journal import JournalError, JournalStats, JournalWriter
from puppet.takes.library import TAKE_SUFFIX, TakeLibrary
from puppet.takes.overdub import PassStack
from puppet.takes.take import Take


def start_take(
    library: TakeLibrary,
    metadata: dict,
    k: int,
    output: str | Path | None = None,
    scene: int | str = 1,
    shot: int | str = 1,
    slate: str | None = None,
) -> JournalWriter:
    """Open the journal of a new take: at ``output`` (its slate from ``slate`` or the file name), else under the
    library's next slate (or ``slate``). A take is never overwritten; every failure is a :class:`JournalError`
    naming the file."""
    if output is not None:
        path = Path(output)
        slate = slate or (path.name[: -len(TAKE_SUFFIX)] if path.name.endswith(TAKE_SUFFIX) else path.stem)
        if path.exists():
            raise JournalError(path, "already exists, and a take is never overwritten; choose another name")
    else:
        path = library.path_for(slate) if slate is not None else library.folder
        if slate is not None and path.exists():
            raise JournalError(path, "already exists; choose another --slate")
    try:
        if output is not None:
            return JournalWriter(path, {**metadata, "slate": slate}, k)
        return library.create(metadata, k, scene, shot, slate)
    except (FileExistsError, ValueError) as exc:
        raise JournalError(path, f"cannot start the take: {exc}") from None
    except OSError as exc:
        raise JournalError(exc.filename or path, f"cannot write: {exc.strerror}") from None


class Recorder:
    """Frames and their events on one timeline, into an optional journal ``sink`` and into memory.

    Frame times are take times; an event's time is moved onto the take's timeline by ``event_offset`` (the
    devices' clock reading at take time zero), set by the caller or by the first frame.
    """

    def __init__(self, sink: JournalWriter | None = None, event_offset: float | None = None, keep: bool = True):
        self.sink = sink
        self.event_offset = event_offset
        self.keep = keep
        self.frames = 0
        self._times: list[float] = []
        self._coeffs: list[np.ndarray] = []
        self._events: list[ControlEvent] = []

    def frame(self, t: float, coeffs: np.ndarray, events=()) -> None:
        """Record one frame at take time ``t`` after the ``events`` (on the devices' clock) it used."""
        off = self.event_offset or 0.0
        shifted = [ControlEvent(ev.device, ev.control, ev.value, ev.t - off, ev.kind) for ev in events]
        c = np.asarray(coeffs, dtype=np.float32).copy()
        if self.sink is not None:
            for ev in shifted:
                self.sink.write_event(ev)
            self.sink.write_frame(t, c)
        if self.keep:
            self._times.append(float(t))
            self._coeffs.append(c)
            self._events.extend(shifted)
        self.frames += 1

    def finish(self, metadata: dict, summary: dict | None = None) -> Take | None:
        """Close the journal (with ``summary``) and return the take held in memory (None when empty or not
        kept); a rate is worked out from the times when ``metadata`` has none."""
        if self.sink is not None and not self.sink.closed:
            self.sink.close(summary) if summary is not None else self.sink.close()
        if not self.keep or not self._coeffs:
            return None
        meta = dict(metadata)
        if "rate" not in meta and len(self._times) > 1:
            meta["rate"] = float((len(self._times) - 1) / max(self._times[-1] - self._times[0], 1e-9))
        return Take(np.array(self._times), np.stack(self._coeffs), list(self._events), meta)


@dataclass
class RecordResult:
    """What a recording did: frames written against those the rate promised, late frames, events, the event
    latencies (median, p99, max in ms), the real seconds it took, and the journal's own figures."""

    frames: int
    expected: int
    events: int
    late_frames: int
    elapsed: float
    interrupted: bool
    latency: dict
    journal: JournalStats

    @property
    def dropped(self) -> int:
        """Frames the rate promised that were not made (the engine skips ahead after a late frame)."""
        return max(0, self.expected - self.frames)

    def summary(self) -> dict:
        """The figures as the take's close-record summary."""
        return {
            "frames": self.frames,
            "expected": self.expected,
            "dropped": self.dropped,
            "late_frames": self.late_frames,
            "events": self.events,
            "elapsed_s": self.elapsed,
            "interrupted": self.interrupted,
            **{key: v for key, v in self.latency.items() if key.endswith("_ms")},
            "max_flush_gap_s": self.journal.max_flush_gap_s,
        }


def record(
    engine,
    drain: Callable[[], list],
    writer: JournalWriter,
    seconds: float,
    *,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    on_frame: Callable[[int, float], None] | None = None,
    on_coeffs: Callable[[float, np.ndarray], None] | None = None,
) -> RecordResult:
    """Run ``engine`` for ``seconds`` on ``clock``, journaling each frame after the events it used.

    Times in the take count from its start (one period before the first frame), events' times too, so frames
    and events share one timeline. Ctrl+C ends the recording early and the take stays whole; the caller closes
    ``writer`` (with :meth:`RecordResult.summary`). ``on_frame(frames so far, take time)`` follows each frame
    (a progress bar), and ``on_coeffs(take time, coefficients)`` gets each frame as journaled (live senders).
    """
    period = engine.period
    rec = Recorder(writer, keep=False)

    def frame(t: float, c: np.ndarray, used: list) -> None:
        if rec.event_offset is None:
            rec.event_offset = t - period
        rec.frame(t - rec.event_offset, c, used)
        if on_coeffs is not None:
            on_coeffs(t - rec.event_offset, c)
        if on_frame is not None:
            on_frame(rec.frames, t - rec.event_offset)

    late0, events0 = engine.stats.late_frames, engine.stats.events
    start = clock()
    interrupted = False
    try:
        engine.run(drain=drain, seconds=seconds, on_frame=frame, clock=clock, sleep=sleep)
    except KeyboardInterrupt:
        interrupted = True
    elapsed = clock() - start
    expected = int(math.floor(seconds * engine.rate + 1e-6))
    if interrupted:
        expected = min(expected, int(math.floor(elapsed * engine.rate + 1e-6)))
    return RecordResult(
        frames=rec.frames,
        expected=expected,
        events=engine.stats.events - events0,
        late_frames=engine.stats.late_frames - late0,
        elapsed=elapsed,
        interrupted=interrupted,
        latency=engine.stats.summary(),
        journal=writer.stats,
    )


COUNT_IN_BEATS = 3
BEAT_SECONDS = 0.5


@dataclass
class PassRecorder:
    """The studio's record button: a count-in, then every frame into a :class:`Recorder`; the first recording
    is a take, each later one an overdub pass over it. ``state``: ``"idle"``, ``"countin"`` or ``"recording"``."""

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
    _t: float = 0.0
    _rec: Recorder | None = None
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
            self._rec = Recorder()
            self._t = 0.0
            return None
        if self.state == "countin":
            self.state = "idle"
            return None
        return self.stop()

    def tick(
        self,
        dt: float,
        take_time: float | None,
        coeffs: np.ndarray,
        events: list | None = None,
        now: float | None = None,
    ) -> bool:
        """Advance one frame: count in, or record ``coeffs`` at ``take_time`` (the time in the take underneath;
        None on a fresh take: time since the recording began). ``now`` is the devices' clock at this frame, so
        the events it used land on the take's timeline. True when a recording just started."""
        if self.state == "countin":
            self._left -= dt
            if self._left <= 0:
                self.state = "recording"
                sink = self.sink_factory(dict(self.metadata)) if self.sink_factory is not None else None
                if sink is not None:
                    self.slate = str(getattr(sink, "metadata", {}).get("slate", "")) or self.slate
                self._rec = Recorder(sink)
                return True
            return False
        if self.state != "recording" or self._rec is None:
            return False
        t = self._t if take_time is None or not self.overdubbing else float(take_time)
        self._t += dt
        if self._rec.event_offset is None:
            self._rec.event_offset = (now - t) if now is not None else 0.0
        self._rec.frame(t, coeffs, events or ())
        return False

    def stop(self) -> Take | None:
        """End the recording: a first take starts the stack, a later one is laid over it as a pass."""
        self.state = "idle"
        rec, self._rec = self._rec, None
        if rec is None:
            return None
        meta = dict(self.metadata)
        if self.slate:
            meta["slate"] = self.slate
        new = rec.finish(meta)
        if new is None:
            return None
        if self.stack is None:
            self.stack = PassStack(new)
        else:
            mask = self.mask if self.mask is not None and self.mask.any() else np.ones(self.k, bool)
            self.stack.record(new, mask, self.punch)
        return self.take

    def undo_pass(self) -> bool:
        """Drop the last overdub pass (the first take itself stays)."""
        return self.stack is not None and self.stack.undo() is not None
