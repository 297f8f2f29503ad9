"""The event contract between the devices and everything downstream: one definition of each part.

A device's reader thread turns raw input into :class:`ControlEvent` values and puts them on an
:class:`EventQueue`; the engine drains the queue on its frame. Status events (connected / disconnected) use the
control name :data:`STATUS`. Times come from one monotonic :data:`Clock`. Nothing here does I/O.
"""

from __future__ import annotations

import math
import queue
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

STATUS = "__status__"
"""The control name of status events: value 1.0 connected, 0.0 disconnected (``kind == "status"``)."""

Clock = Callable[[], float]
"""A clock: seconds on one monotonic timeline, shared by every device and the engine."""

MONOTONIC: Clock = time.monotonic
"""The default clock."""


@dataclass(frozen=True, slots=True)
class ControlEvent:
    """One input from one control: ``value`` normalised (0..1 faders, -1..1 axes, 0/1 buttons, a signed step
    for relative encoders), ``t`` in seconds on the one monotonic clock the devices share.

    ``kind`` is ``"continuous"`` (the latest value wins), ``"button"`` (every edge counts), ``"relative"``
    (steps add up) or ``"status"`` (connected / disconnected).
    """

    device: str
    control: str
    value: float
    t: float
    kind: str = "continuous"

    def to_json(self) -> dict:
        """The event as one JSON-lines record (the format ``facepuppet monitor --log`` writes). A value that is
        not finite (NaN, an infinity: what a broken sensor may send) is kept, flagged: ``"value": null`` with
        ``"nonfinite": "nan"`` (or ``"inf"``, ``"-inf"``), since strict JSON has no such numbers."""
        value = self.value
        d = {"device": self.device, "control": self.control, "value": value, "t": self.t, "kind": self.kind}
        if not math.isfinite(value):
            d["value"] = None
            d["nonfinite"] = "nan" if value != value else ("inf" if value > 0 else "-inf")
        return d

    @classmethod
    def from_json(cls, d: dict) -> ControlEvent:
        """The event of a :meth:`to_json` record (a flagged non-finite value comes back as NaN or an infinity)."""
        flag = d.get("nonfinite")
        value = float(flag) if flag in ("nan", "inf", "-inf") else float(d["value"])
        # names interned: a take of millions of events from a few controls holds each name once, not per event
        return cls(
            sys.intern(str(d["device"])),
            sys.intern(str(d["control"])),
            value,
            float(d["t"]),
            sys.intern(str(d.get("kind", "continuous"))),
        )


class EventQueue:
    """The one-way channel from device threads to the frame loop: put from any thread, drain in the loop."""

    def __init__(self) -> None:
        self._q: queue.SimpleQueue[ControlEvent] = queue.SimpleQueue()

    def put(self, event: ControlEvent) -> None:
        self._q.put(event)

    def drain(self) -> list[ControlEvent]:
        """Every event queued so far, in arrival order."""
        out = []
        try:
            while True:
                out.append(self._q.get_nowait())
        except queue.Empty:
            return out

    def get(self, timeout: float | None = None) -> ControlEvent | None:
        """The next event, waiting up to ``timeout`` seconds (None when none came)."""
        try:
            return self._q.get(timeout=timeout)
        except queue.Empty:
            return None
