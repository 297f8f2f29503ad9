"""The VMC backend: a receiver of the VMC protocol (Virtual Motion Capture's OSC messages over UDP), so that what
a VMC sender sends (``facepuppet perform --send vmc://``, a face tracker with "perfect sync" blendshapes) shows
in ``facepuppet monitor`` and can drive the studio through a mapping.

``vmc://127.0.0.1:39539`` listens on UDP port 39539 (VMC's usual port) of the loopback interface; the default
host is 127.0.0.1, and ``vmc://0.0.0.0:39539`` listens on every interface. Port 0 takes any free port (the
device's ``.port`` says which); ``name`` renames the device. Two programs cannot listen on one port: to watch
what VSeeFace would get, stop its receiver (or send to another port as well, ``--send`` twice).

Events, one per value a frame applies: ``/VMC/Ext/Blend/Val NAME VALUE`` messages are held until the frame's
``/VMC/Ext/Blend/Apply``, then each becomes an event of control ``NAME`` (``JawOpen``, ``EyeBlinkLeft``, as the
sender spells it) with its value clipped to 0..1. The head bone (``/VMC/Ext/Bone/Pos Head px py pz qx qy qz qw``)
becomes ``HeadYaw``, ``HeadPitch``, ``HeadRoll`` in radians, read in Unity's convention as VMC's bones are
(``Quaternion.Euler(pitch, yaw, roll)``: roll about z, then pitch about x, then yaw about y). ``/VMC/Ext/OK``,
``/VMC/Ext/T`` and the root and other bones are understood and ignored; other addresses are ignored and counted.
The OSC parsing here is pure; the socket and the reader thread are :class:`devices.osc.OscDevice`'s.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

from devices.base import DeviceInfo, DeviceSpec
from devices.events import Clock, ControlEvent, EventQueue
from devices.osc import OscDevice, OscStats

__all__ = [
    "DEFAULT_HOST",
    "DEFAULT_PORT",
    "HEAD_CONTROLS",
    "VmcDevice",
    "VmcParser",
    "enumerate_devices",
    "euler_from_quaternion",
    "open_device",
]

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 39539
BLEND_VAL = "/VMC/Ext/Blend/Val"
BLEND_APPLY = "/VMC/Ext/Blend/Apply"
BONE_POS = "/VMC/Ext/Bone/Pos"
HEAD_BONE = "Head"
HEAD_CONTROLS = ("HeadYaw", "HeadPitch", "HeadRoll")
"""The controls of the head bone's rotation (radians), named as Live Link Face names its head columns."""
KNOWN = frozenset({"/VMC/Ext/OK", "/VMC/Ext/T", "/VMC/Ext/Root/Pos", "/VMC/Ext/Cam", "/VMC/Ext/Hmd/Pos"})
"""VMC addresses understood and not turned into events."""


def euler_from_quaternion(qx: float, qy: float, qz: float, qw: float) -> tuple[float, float, float]:
    """``(yaw, pitch, roll)`` in radians of a rotation in Unity's convention (``Quaternion.Euler(pitch, yaw,
    roll)``, i.e. ``q = q_yaw * q_pitch * q_roll``); the inverse of facepuppet's VMC sender's head quaternion."""
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw) or 1.0
    x, y, z, w = qx / n, qy / n, qz / n, qw / n
    r02 = 2 * (x * z + w * y)
    r10 = 2 * (x * y + w * z)
    r11 = 1 - 2 * (x * x + z * z)
    r12 = 2 * (y * z - w * x)
    r22 = 1 - 2 * (x * x + y * y)
    pitch = math.asin(max(-1.0, min(1.0, -r12)))
    return math.atan2(r02, r22), pitch, math.atan2(r10, r11)


def _number(value: object) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return None
    return float(value)


class VmcParser:
    """VMC messages in, control events out (pure: no I/O, no clock). Blendshape values wait for the frame's
    Apply; ``frames`` counts the Applies, ``ignored`` the messages that were not understood."""

    def __init__(self, device: str) -> None:
        self.device = device
        self.frames = 0
        self.ignored = 0
        self.last_ignored: str | None = None
        self._blend: dict[str, float] = {}

    def _ignore(self, address: str, args: Sequence[object]) -> list[ControlEvent]:
        self.ignored += 1
        self.last_ignored = f"{address} {' '.join(repr(a)[:40] for a in args)}".strip()
        return []

    def feed(self, address: str, args: Sequence[object], t: float) -> list[ControlEvent]:
        """The events one message makes at time ``t`` (most make none until the frame's Apply)."""
        if address == BLEND_VAL:
            value = _number(args[1]) if len(args) == 2 and isinstance(args[0], str) else None
            if value is None:
                return self._ignore(address, args)
            self._blend[args[0]] = min(1.0, max(0.0, value))
            return []
        if address == BLEND_APPLY:
            self.frames += 1
            events = [ControlEvent(self.device, name, v, t) for name, v in self._blend.items()]
            self._blend.clear()
            return events
        if address == BONE_POS:
            if len(args) < 8 or not isinstance(args[0], str):
                return self._ignore(address, args)
            if args[0] != HEAD_BONE:
                return []
            q = [_number(a) for a in args[4:8]]
            if any(v is None for v in q):
                return self._ignore(address, args)
            angles = euler_from_quaternion(*q)
            return [ControlEvent(self.device, c, a, t) for c, a in zip(HEAD_CONTROLS, angles, strict=True)]
        if address in KNOWN or address.startswith("/VMC/Ext/Tra/") or address.startswith("/VMC/Ext/Set/"):
            return []
        return self._ignore(address, args)


@dataclass
class VmcStats(OscStats):
    """What a VMC receiver got, for its status line."""

    frames: int = 0

    def counts(self) -> str:
        return f"{self.messages} messages, {self.frames} frames, {self.events} events"

    def summary(self, ignored: str = "messages") -> str:
        """One line such as ``5400 messages, 100 frames, 5300 events``."""
        return super().summary(ignored)


class VmcDevice(OscDevice):
    """A UDP port receiving the VMC protocol; the socket and reader thread are :class:`OscDevice`'s."""

    scheme = "vmc"
    default_port = DEFAULT_PORT

    def __init__(self, spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic):
        super().__init__(spec, events, clock)
        self.stats = VmcStats()
        self.parser = VmcParser(self.name)

    def _on_message(self, address: str, *args: object) -> None:
        events = self.parser.feed(address, args, self.clock())
        stats = self.stats
        stats.messages += 1
        stats.events += len(events)
        stats.frames = self.parser.frames
        stats.ignored_args = self.parser.ignored
        stats.last_ignored = self.parser.last_ignored
        self._pending.extend(events)


def open_device(spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic) -> VmcDevice:
    """A VMC receiver for ``spec``, not yet opened (a malformed port raises DeviceError)."""
    return VmcDevice(spec, events, clock)


def enumerate_devices() -> list[DeviceInfo]:
    """VMC has no discovery: one entry describing the default receiver, for ``facepuppet devices``."""
    return [
        DeviceInfo(
            "vmc",
            f"vmc://{DEFAULT_HOST}:{DEFAULT_PORT}",
            f"VMC receiver on UDP {DEFAULT_HOST}:{DEFAULT_PORT} (blendshapes and head from a VMC sender)",
        )
    ]
