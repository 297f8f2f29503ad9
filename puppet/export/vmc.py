"""The bytes a live sender puts on the wire: OSC bundles for the VMC protocol and for plain OSC, and the head's
rotation as VMC's quaternion. Pure: no sockets, no clock, and nothing of python-osc is imported.

A frame's bundle always has the same addresses, strings and types; only its floats change. So each layout is
encoded once as a :class:`BundleTemplate`, and a frame only writes its floats into their slots: about 10 us a
frame where building the same bundle with python-osc's builders takes 1.5 ms (the tests check the bytes against
python-osc's builders and parse them back with its parser).

VMC (Virtual Motion Capture protocol, https://protocol.vmc.info): a frame is one bundle of ``/VMC/Ext/OK 1``,
``/VMC/Ext/T time``, ``/VMC/Ext/Bone/Pos "Head" px py pz qx qy qz qw`` when the frame has a head rotation, one
``/VMC/Ext/Blend/Val name value`` per blendshape (the 52 ARKit names as Live Link Face spells them, the names
"perfect sync" avatars give their blendshape clips), then ``/VMC/Ext/Blend/Apply``.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

import numpy as np

from puppet.capture.arkit import ARKIT_NAMES

FLOAT = None
"""A float slot in a :class:`BundleTemplate` message's arguments, filled in each frame."""

IMMEDIATELY = b"\x00\x00\x00\x00\x00\x00\x00\x01"
"""The OSC time tag that means "now" (a live face wants the newest value, not a scheduled one)."""

VMC_OK = "/VMC/Ext/OK"
VMC_TIME = "/VMC/Ext/T"
VMC_BONE = "/VMC/Ext/Bone/Pos"
VMC_BLEND = "/VMC/Ext/Blend/Val"
VMC_APPLY = "/VMC/Ext/Blend/Apply"
HEAD_BONE = "Head"
"""The Unity humanoid bone name VMC's head rotation goes to."""

OSC_PREFIX = "/facepuppet"
"""The address prefix of the plain OSC sender: ``/facepuppet/pc1``, ``/facepuppet/arkit/JawOpen``, ..."""


def osc_string(text: str) -> bytes:
    """An OSC string: UTF-8, NUL-terminated, padded with NULs to a multiple of 4 bytes."""
    data = text.encode("utf-8") + b"\x00"
    return data + b"\x00" * (-len(data) % 4)


def osc_message(address: str, args: Sequence[object]) -> bytes:
    """One OSC message with string, int (``i``) and float (``f``; :data:`FLOAT` is a 0.0 placeholder) arguments."""
    tags = ","
    body = b""
    for arg in args:
        if arg is FLOAT or isinstance(arg, float):
            tags += "f"
            body += struct.pack(">f", 0.0 if arg is FLOAT else arg)
        elif isinstance(arg, bool | int):
            tags += "i"
            body += struct.pack(">i", int(arg))
        elif isinstance(arg, str):
            tags += "s"
            body += osc_string(arg)
        else:
            raise TypeError(f"OSC argument {arg!r}: only str, int and float are encoded here")
    return osc_string(address) + osc_string(tags) + body


class BundleTemplate:
    """An OSC bundle (time tag "immediately") of fixed messages whose :data:`FLOAT` arguments are slots.

    :meth:`fill` writes one value per slot, in the order the slots appear, and returns the datagram. Every OSC
    field is 4-byte aligned, so the slots are indices into the bundle seen as big-endian float32s. One template
    belongs to one thread (``fill`` writes into its buffer).
    """

    def __init__(self, messages: Sequence[tuple[str, Sequence[object]]]) -> None:
        parts = [b"#bundle\x00", IMMEDIATELY]
        slots: list[int] = []
        offset = 16
        for address, args in messages:
            msg = osc_message(address, args)
            offset += 4  # the element's size
            pos = offset + len(osc_string(address)) + len(osc_string("," + "x" * len(args)))
            for arg in args:
                if arg is FLOAT:
                    slots.append(pos // 4)
                pos += 4 if arg is FLOAT or isinstance(arg, int | float) else len(osc_string(arg))
            parts += [struct.pack(">i", len(msg)), msg]
            offset += len(msg)
        self.template = b"".join(parts)
        self._buf = np.frombuffer(bytearray(self.template), dtype=">f4")
        self._slots = np.array(slots, dtype=np.intp)
        self.n_slots = len(slots)

    def fill(self, values: Sequence[float] | np.ndarray) -> bytes:
        """The bundle with ``values`` (one per slot, as float32) in its slots."""
        self._buf[self._slots] = values
        return self._buf.tobytes()


def head_quaternion(yaw: float, pitch: float, roll: float) -> tuple[float, float, float, float]:
    """The head's rotation as VMC sends it, ``(qx, qy, qz, qw)``, from yaw, pitch and roll in radians.

    The convention is Unity's, as VMC's bones are: a left-handed frame (x right, y up, z forward, out of the
    avatar's face), and the angles are those of ``Quaternion.Euler(pitch, yaw, roll)`` (in radians here): roll
    about z first, then pitch about x, then yaw about y, so ``q = q_yaw * q_pitch * q_roll``. The capture's
    angles (Live Link Face's ``HeadYaw``, ``HeadPitch``, ``HeadRoll``) are passed through as they are.
    """
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    # q_yaw * q_pitch = (cy sp, sy cp, -sy sp, cy cp); then times q_roll = (0, 0, sr, cr)
    ax, ay, az, aw = cy * sp, sy * cp, -sy * sp, cy * cp
    return (ax * cr + ay * sr, ay * cr - ax * sr, az * cr + aw * sr, aw * cr - az * sr)


class VmcFrames:
    """Encodes frames of blendshape weights (and an optional head rotation) as VMC bundles.

    ``names`` are the blendshape names in the order of the weights (default the 52 ARKit names); ``ok`` and
    ``time`` add ``/VMC/Ext/OK 1`` and ``/VMC/Ext/T``.
    """

    def __init__(self, names: Sequence[str] = ARKIT_NAMES, ok: bool = True, time: bool = True) -> None:
        self.names = list(names)
        self.ok, self.time = ok, time
        self._templates = {head: BundleTemplate(self.messages(head)) for head in (False, True)}
        self._values = {head: np.zeros(t.n_slots, dtype=np.float64) for head, t in self._templates.items()}

    def messages(self, head: bool) -> list[tuple[str, list]]:
        """The messages of a frame (with the head bone or without), their floats as :data:`FLOAT` slots."""
        out: list[tuple[str, list]] = []
        if self.ok:
            out.append((VMC_OK, [1]))
        if self.time:
            out.append((VMC_TIME, [FLOAT]))
        if head:
            out.append((VMC_BONE, [HEAD_BONE, *[FLOAT] * 7]))
        out += [(VMC_BLEND, [name, FLOAT]) for name in self.names]
        out.append((VMC_APPLY, []))
        return out

    def encode(self, weights: Sequence[float] | np.ndarray, t: float = 0.0, head=None) -> bytes:
        """One frame's bundle: ``weights`` (one per name), time ``t`` in seconds, ``head`` (yaw, pitch, roll) in
        radians or None."""
        has_head = head is not None
        values = self._values[has_head]
        i = 0
        if self.time:
            values[0] = t
            i = 1
        if has_head:
            values[i : i + 3] = 0.0  # the bone's local position: receivers keep the avatar's own
            values[i + 3 : i + 7] = head_quaternion(*(float(a) for a in head))
            i += 7
        values[i:] = weights
        return self._templates[has_head].fill(values)


class OscFrames:
    """Encodes frames as plain OSC bundles: ``PREFIX/pc1`` .. ``PREFIX/pcK`` (the coefficients in sigma, one float
    each), ``PREFIX/arkit/NAME`` for each blendshape weight when ``names`` are given, ``PREFIX/head yaw pitch
    roll`` (radians) when a frame has a head rotation, and ``PREFIX/time``."""

    def __init__(self, k: int, names: Sequence[str] = (), prefix: str = OSC_PREFIX) -> None:
        self.k, self.names, self.prefix = int(k), list(names), prefix.rstrip("/")
        self._templates = {head: BundleTemplate(self.messages(head)) for head in (False, True)}
        self._values = {head: np.zeros(t.n_slots, dtype=np.float64) for head, t in self._templates.items()}

    def messages(self, head: bool) -> list[tuple[str, list]]:
        """The messages of a frame, their floats as :data:`FLOAT` slots."""
        p = self.prefix
        out: list[tuple[str, list]] = [(f"{p}/time", [FLOAT])]
        out += [(f"{p}/pc{i + 1}", [FLOAT]) for i in range(self.k)]
        out += [(f"{p}/arkit/{name}", [FLOAT]) for name in self.names]
        if head:
            out.append((f"{p}/head", [FLOAT] * 3))
        return out

    def encode(self, coeffs, weights=None, t: float = 0.0, head=None) -> bytes:
        """One frame's bundle: ``coeffs`` (k,), ``weights`` (one per name, when names were given), time ``t``,
        ``head`` (yaw, pitch, roll) or None."""
        has_head = head is not None
        values = self._values[has_head]
        values[0] = t
        values[1 : 1 + self.k] = coeffs
        end = 1 + self.k + len(self.names)
        if self.names:
            values[1 + self.k : end] = weights
        if has_head:
            values[end : end + 3] = head
        return self._templates[has_head].fill(values)


__all__ = [
    "FLOAT",
    "HEAD_BONE",
    "OSC_PREFIX",
    "BundleTemplate",
    "OscFrames",
    "VmcFrames",
    "head_quaternion",
    "osc_message",
    "osc_string",
]
