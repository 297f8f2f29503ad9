"""Replay of an event log (``replay://events.jsonl``): the JSON lines ``facepuppet monitor --log`` writes.

Each line is one event: ``{"device": ..., "control": ..., "value": ..., "t": ..., "kind": ...}``. The device
re-emits them with their original spacing (``?speed=2`` plays twice as fast, ``?loop=1`` repeats), so a
performance recorded from real hardware can drive the face again with none attached.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterable
from pathlib import Path

from devices.base import Device, DeviceError, DeviceInfo, DeviceSpec
from devices.events import Clock, ControlEvent, EventQueue
from puppet.errors import read_user_text


def read_log(path: str | Path) -> list[ControlEvent]:
    """Every event of a JSON-lines log, in file order; a bad line is a DeviceError naming file and line."""
    path = Path(path)
    events = []
    text = read_user_text(path, "event log", missing="no such event log", kind=DeviceError)
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            events.append(ControlEvent.from_json(json.loads(line)))
        except (json.JSONDecodeError, KeyError, TypeError, ValueError, AttributeError, RecursionError) as exc:
            why = " ".join(str(exc).split())[:80] or type(exc).__name__
            raise DeviceError(f"{path}:{n}: not an event record ({why}); each line is one JSON event") from None
    return events


class ReplayDevice(Device):
    """Re-emits a logged performance with its original timing, restamped on this device's clock."""

    scheme = "replay"

    def __init__(self, spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic) -> None:
        super().__init__(spec, events, clock, name=f"replay:{Path(spec.target).stem}")
        self.log = read_log(spec.target)
        self.speed = spec.float_param("speed", 1.0)
        self.loop = spec.param("loop", "0") not in ("0", "false", "")
        self._i = 0
        self._t0 = 0.0
        self._wake = threading.Event()
        self.finished = threading.Event()

    def _connect(self) -> None:
        self._t0 = self.clock()
        self._i = 0

    def _read(self) -> Iterable[ControlEvent]:
        if not self.log:
            self._wake.wait(0.25)
            return []
        if self._i >= len(self.log):
            if not self.loop:
                self.finished.set()
                self._wake.wait(0.25)
                return []
            self._i = 0
            self._t0 = self.clock()
        first = self.log[0].t
        ev = self.log[self._i]
        due = self._t0 + (ev.t - first) / self.speed
        wait = due - self.clock()
        if wait > 0:
            self._wake.wait(wait)
            if self.closed:
                return []
        self._i += 1
        return [ControlEvent(ev.device, ev.control, ev.value, self.clock(), ev.kind)]

    def _disconnect(self) -> None:
        pass

    def _interrupt(self) -> None:
        self._wake.set()


def open_device(spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic) -> Device:
    """A replay device for ``replay://LOG.jsonl``."""
    return ReplayDevice(spec, events, clock)


def enumerate_devices() -> list[DeviceInfo]:
    """Logs are files: nothing to list."""
    return []
