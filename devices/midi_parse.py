"""A stateful parser of raw MIDI bytes into ``(control, value, kind)`` tuples, pure Python (no MIDI library).

It reads what rtmidi delivers (one message's byte list) and also a plain byte stream, with running status,
interleaved real-time bytes and SysEx skipped, so it can be tested from real bytes. Names come from a
:class:`~devices.midi_profiles.MidiProfile` when one is given, else raw names: ``cc7``, ``note36``,
``nrpn300``, ``rpn0``, ``pitchbend``, ``pressure``, ``aftertouch36``. The channel is never part of a name;
with a channel filter, messages on other channels are dropped.

Values: a 7-bit CC is value/127; a note is kind ``"button"``, velocity/127 on note-on and 0 on note-off (or
note-on with velocity 0); pitch bend is -1..1 with 8192 at 0; a relative encoder is kind ``"relative"`` with the
signed number of steps (zero steps emit nothing); pressure and aftertouch are value/127.

14-bit values (a profile's ``bits = 14`` CC, MSB CC n with LSB CC n+32; NRPN/RPN data entry, MSB CC 6 with
LSB CC 38) are (msb * 128 + lsb) / 16383. **Choice:** every half emits the combined value at once, the other
half keeping its last value. So an MSB alone (a 7-bit sender, or an MSB-only change) takes effect at once,
and the value lands exactly after both halves in either order (some senders put the LSB first). The cost:
between the two halves of one change there is one event off by less than 128/16383 (0.8%); both halves come
in the same JACK period, so the frame loop, where the latest value wins, sees only the final value. (MIDI 1.0
says a new MSB resets the LSB to 0; that makes an LSB-first sender land wrong, so we do not.)

NRPN: CC 99/98 select the parameter (either order), CC 101/100 an RPN (127/127 deselects); the data-entry CCs
6 and 38 then carry its value and are consumed. Before any selection, CC 6 and 38 are plain controls. A
profile's ``nrpn = false`` turns this off. Data increment/decrement (CC 96/97) of a selected parameter, program
change, SysEx and system messages are ignored.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

from .midi_profiles import MidiControl, MidiProfile

DATA_ENTRY_MSB, DATA_ENTRY_LSB = 6, 38
DATA_INCREMENT, DATA_DECREMENT = 96, 97
NRPN_LSB, NRPN_MSB, RPN_LSB, RPN_MSB = 98, 99, 100, 101

_SYSTEM_COMMON_LENGTH = {0xF1: 1, 0xF2: 2, 0xF3: 1, 0xF4: 0, 0xF5: 0, 0xF6: 0}


class Parsed(NamedTuple):
    """One parsed input: the control's name, its value and the event kind (see :class:`ControlEvent`)."""

    control: str
    value: float
    kind: str


def decode_relative(value: int, encoding: str) -> int:
    """The signed steps a relative encoder's 7-bit ``value`` means in ``encoding``.

    ``twos_complement``: 1..63 up, 127..64 down (127 = -1); ``binary_offset``: 64 none, 65.. up, 63.. down;
    ``sign_magnitude``: bit 6 the sign (set = down), bits 0-5 the steps (1 = +1, 65 = -1).
    """
    if encoding == "twos_complement":
        return value - 128 if value >= 64 else value
    if encoding == "binary_offset":
        return value - 64
    if encoding == "sign_magnitude":
        return -(value & 0x3F) if value & 0x40 else value & 0x3F
    raise ValueError(f"unknown relative encoding {encoding!r}")


def pitchbend_value(raw: int) -> float:
    """Pitch bend's 14-bit ``raw`` value (0..16383, 8192 centre) as -1..1, exactly 0 at the centre."""
    return (raw - 8192) / (8192.0 if raw < 8192 else 8191.0)


class MidiParser:
    """Turns MIDI bytes into :class:`Parsed` tuples, named by ``profile`` (or raw names) and filtered to
    ``channel`` (1-16, None for all); keeps the running status, 14-bit halves and NRPN selection between calls.
    """

    def __init__(self, profile: MidiProfile | None = None, channel: int | None = None, nrpn: bool | None = None):
        if channel is not None and not 1 <= channel <= 16:
            raise ValueError(f"MIDI channel {channel} is not 1-16")
        self.profile = profile
        self.channel = channel
        self.nrpn = (profile.nrpn if profile is not None else True) if nrpn is None else nrpn
        self._tables: dict[str, dict[tuple[int | None, int | None], MidiControl]] = {
            "cc": {},
            "lsb": {},
            "note": {},
            "nrpn": {},
            "pitchbend": {},
            "pressure": {},
            "aftertouch": {},
        }
        for c in profile.controls if profile is not None else ():
            self._tables[c.source][(c.channel, c.number)] = c
            if c.source == "cc" and c.bits == 14:
                self._tables["lsb"][(c.channel, c.number + 32)] = c
        self.reset()

    def reset(self) -> None:
        """Forget the running status, half-received messages, 14-bit halves and NRPN selections."""
        self._status: int | None = None
        self._need = 0
        self._data: list[int] = []
        self._sysex = False
        self._hires: dict[tuple[int, str], list[int]] = {}  # (channel, control name) -> [msb, lsb]
        # channel -> [the active selection "nrpn"/"rpn"/None, NRPN [msb, lsb], RPN [msb, lsb]]
        self._select: dict[int, list] = {}
        # (channel, "nrpn"/"rpn", parameter) -> its value's [msb, lsb]
        self._param_data: dict[tuple[int, str, int], list[int]] = {}

    # ---- bytes -------------------------------------------------------------------------------------------
    def feed(self, data: Iterable[int]) -> list[Parsed]:
        """Parse bytes (one rtmidi message, or any run of a MIDI stream) into the inputs they complete."""
        out: list[Parsed] = []
        for b in data:
            b = int(b)
            if b >= 0xF8:  # real-time: may come anywhere, touches nothing
                continue
            if b == 0xF0:
                self._sysex, self._status, self._data = True, None, []
                continue
            if b == 0xF7:
                self._sysex = False
                continue
            if b >= 0xF0:  # system common: cancels running status, its data bytes are skipped
                self._sysex, self._status, self._data = False, b, []
                self._need = _SYSTEM_COMMON_LENGTH[b]
                continue
            if b >= 0x80:
                self._sysex, self._status, self._data = False, b, []
                self._need = 1 if 0xC0 <= b < 0xE0 else 2
                continue
            if self._sysex or self._status is None:
                continue
            self._data.append(b)
            if len(self._data) >= self._need:
                status, d = self._status, self._data
                self._data = []
                if status >= 0xF0:
                    self._status = None
                else:
                    self._message(status, d, out)
        return out

    def _message(self, status: int, d: list[int], out: list[Parsed]) -> None:
        ch = (status & 0x0F) + 1
        if self.channel is not None and ch != self.channel:
            return
        typ = status & 0xF0
        if typ == 0xB0:
            self._cc(ch, d[0], d[1], out)
        elif typ == 0x90 or typ == 0x80:
            c = self._find("note", ch, d[0])
            velocity = d[1] if typ == 0x90 else 0
            out.append(Parsed(c.name if c else f"note{d[0]}", velocity / 127.0, "button"))
        elif typ == 0xE0:
            raw = d[0] | (d[1] << 7)
            c = self._find("pitchbend", ch, None)
            if c is not None and c.unipolar:
                out.append(Parsed(c.name, raw / 16383.0, c.kind))
            else:
                out.append(Parsed(c.name if c else "pitchbend", pitchbend_value(raw), "continuous"))
        elif typ == 0xD0:
            c = self._find("pressure", ch, None)
            out.append(Parsed(c.name if c else "pressure", d[0] / 127.0, "continuous"))
        elif typ == 0xA0:
            c = self._find("aftertouch", ch, d[0])
            out.append(Parsed(c.name if c else f"aftertouch{d[0]}", d[1] / 127.0, "continuous"))
        # 0xC0 program change: ignored

    def _find(self, table: str, ch: int, number: int | None) -> MidiControl | None:
        t = self._tables[table]
        return t.get((ch, number)) or t.get((None, number))

    # ---- control change ----------------------------------------------------------------------------------
    def _cc(self, ch: int, n: int, v: int, out: list[Parsed]) -> None:
        if self.nrpn and self._nrpn(ch, n, v, out):
            return
        lsb_of = self._find("lsb", ch, n)
        if lsb_of is not None:
            halves = self._hires.setdefault((ch, lsb_of.name), [0, 0])
            halves[1] = v
            out.append(Parsed(lsb_of.name, (halves[0] * 128 + halves[1]) / 16383.0, lsb_of.kind))
            return
        c = self._find("cc", ch, n)
        if c is None:
            out.append(Parsed(f"cc{n}", v / 127.0, "continuous"))
        elif c.bits == 14:
            halves = self._hires.setdefault((ch, c.name), [0, 0])
            halves[0] = v
            out.append(Parsed(c.name, (halves[0] * 128 + halves[1]) / 16383.0, c.kind))
        elif c.relative is not None:
            steps = decode_relative(v, c.relative)
            if steps:
                out.append(Parsed(c.name, float(steps), "relative"))
        else:
            out.append(Parsed(c.name, v / 127.0, c.kind))

    def _nrpn(self, ch: int, n: int, v: int, out: list[Parsed]) -> bool:
        """Handle the NRPN/RPN CCs; True when ``n`` was consumed."""
        sel = self._select.get(ch)
        if n in (NRPN_MSB, NRPN_LSB, RPN_MSB, RPN_LSB):
            if sel is None:
                sel = self._select[ch] = [None, [0, 0], [0, 0]]
            kind = "nrpn" if n in (NRPN_MSB, NRPN_LSB) else "rpn"
            param = sel[1] if kind == "nrpn" else sel[2]
            param[0 if n in (NRPN_MSB, RPN_MSB) else 1] = v
            sel[0] = kind
            if kind == "rpn" and param == [127, 127]:  # the RPN null function deselects
                sel[0] = None
            return True
        if sel is None or sel[0] is None:
            return False
        if n in (DATA_INCREMENT, DATA_DECREMENT):
            return True
        if n not in (DATA_ENTRY_MSB, DATA_ENTRY_LSB):
            return False
        kind = sel[0]
        msb, lsb = sel[1] if kind == "nrpn" else sel[2]
        param = msb * 128 + lsb
        value = self._param_data.setdefault((ch, kind, param), [0, 0])
        value[0 if n == DATA_ENTRY_MSB else 1] = v
        c = self._find("nrpn", ch, param) if kind == "nrpn" else None
        if c is None:
            out.append(Parsed(f"{kind}{param}", (value[0] * 128 + value[1]) / 16383.0, "continuous"))
        elif c.bits == 7:
            if n == DATA_ENTRY_MSB:
                out.append(Parsed(c.name, value[0] / 127.0, c.kind))
        else:
            out.append(Parsed(c.name, (value[0] * 128 + value[1]) / 16383.0, c.kind))
        return True


class ArrivalClock:
    """The arrival times of one port's messages on the reader's clock, rebuilt from rtmidi's delta times.

    rtmidi measures each message's delta (seconds since the previous one) where the MIDI API hands it over: in
    JACK's process callback, once a period, on JACK's clock. Their running sum is every arrival up to one
    unknown offset from the first. The offset is the smallest ``now - sum`` seen so far, ``now`` being when the
    reader took each message off rtmidi's queue: a message is never taken before it came, so this can only
    overestimate the offset, by the shortest wait any message had (a fraction of a millisecond when the reader
    is idle). Hence a stamp is never later than the moment its message was taken, never earlier than the
    previous stamp, and stays at the arrival while a busy interpreter keeps the reader waiting for the GIL.
    The estimate may rise by :attr:`drift` seconds a second (one clock running slower than the other) when a
    later wait is longer. :meth:`reset` for a new port: rtmidi starts its deltas again from 0.
    """

    drift = 1e-4

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._since_first = 0.0
        self._offset: float | None = None
        self._seen = 0.0
        self._last = float("-inf")

    def stamp(self, delta: float, now: float) -> float:
        """The arrival time of the message rtmidi gave with ``delta``, taken off its queue at ``now``."""
        if delta > 0.0:
            self._since_first += delta
        bound = now - self._since_first
        if self._offset is None:
            offset = bound
        else:
            offset = min(self._offset + self.drift * max(now - self._seen, 0.0), bound)
        self._offset, self._seen = offset, now
        t = self._since_first + offset
        if t < self._last:
            t = self._last
        self._last = t
        return t
