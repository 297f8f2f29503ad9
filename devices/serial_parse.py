"""The serial sensors' line protocol and the calibration of their raw ranges, kept free of pyserial.

A microcontroller (an Arduino data glove, a box of potentiometers) prints one line per reading: numbers separated
by commas or whitespace (``512,300,1023``), or ``name=value`` pairs (``thumb=512 index=300``). :class:`LineParser`
turns arbitrary byte chunks into those readings and skips whatever is not one (a half line at the start, garbage,
a sketch's banner, overlong lines), counting it for the status instead of raising. :class:`Calibration` maps each
control's raw range to 0..1 and lives in a small versioned TOML file; :class:`Calibrator` records the ranges.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from devices.base import DeviceError

__all__ = [
    "CALIBRATION_VERSION",
    "Calibration",
    "CalibrationError",
    "Calibrator",
    "ControlRange",
    "LineParser",
    "ParserStats",
    "Reading",
    "parse_channels",
    "parse_range",
]

Reading = tuple[tuple[str, float], ...]
"""One parsed line: its ``(control, raw value)`` pairs in the order the line gave them."""

MAX_LINE = 1024
"""Bytes a line may hold before it is dropped as overlong (up to the next newline)."""

CALIBRATION_VERSION = 1
"""The calibration file format this code writes; files from a newer version are refused."""

RELEARN_LINES = 3
"""Consecutive numeric lines with one new field count after which an unnamed stream adopts that count."""

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-/]*\Z")
_PAIR_SEP = re.compile(r"\s*[=:]\s*")
_FIELD_SEP = re.compile(r"[,\s]+")
_CHANNEL_RANGE = re.compile(r"([A-Za-z_][A-Za-z0-9_]*?)(\d+)\.\.(?:([A-Za-z_][A-Za-z0-9_]*?))?(\d+)\Z")


# ---- the spec's small grammars ---------------------------------------------------------------------------------
def parse_channels(text: str) -> list[str]:
    """The control names of a ``channels`` list: ``thumb,index,middle``, with ``flex1..flex5`` expanding to
    ``flex1, flex2, ..., flex5``; a malformed or repeated name is a ValueError naming it.
    """
    names: list[str] = []
    for item in (part.strip() for part in text.split(",")):
        if not item:
            raise ValueError(f"empty channel name in {text!r}")
        m = _CHANNEL_RANGE.match(item)
        if m and (m.group(3) is None or m.group(3) == m.group(1)):
            prefix, lo, hi = m.group(1), int(m.group(2)), int(m.group(4))
            if hi < lo:
                raise ValueError(f"channel range {item!r} runs backwards")
            if hi - lo >= 1024:
                raise ValueError(f"channel range {item!r} is too long")
            names.extend(f"{prefix}{i}" for i in range(lo, hi + 1))
        elif _NAME.match(item):
            names.append(item)
        else:
            raise ValueError(
                f"{item!r} is not a channel name (letters, digits, _ . - /, not starting with a digit)"
            )
    seen = set()
    for n in names:
        if n in seen:
            raise ValueError(f"channel {n!r} is listed twice")
        seen.add(n)
    return names


def parse_range(text: str) -> tuple[float, float]:
    """A raw range ``LO:HI`` (or ``LO..HI``), e.g. ``0:1023`` for a 10-bit ADC; LO must be below HI."""
    sep = ".." if ".." in text else ":"
    lo_text, _, hi_text = text.partition(sep)
    try:
        lo, hi = float(lo_text), float(hi_text)
    except ValueError:
        raise ValueError(f"range {text!r} is not LO:HI (e.g. 0:1023)") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo >= hi:
        raise ValueError(f"range {text!r} must have LO < HI, both finite")
    return lo, hi


# ---- the line parser -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ParserStats:
    """A snapshot of a parser's counters, for a device's status line."""

    lines_ok: int
    lines_bad: int
    bytes_dropped: int
    fields_ignored: int
    last_bad: str | None

    def summary(self) -> str:
        """One line such as ``1200 lines, 2 bad (last: 'Glove v2 ready': not a number), 31 bytes dropped``."""
        text = f"{self.lines_ok} lines, {self.lines_bad} bad"
        if self.last_bad:
            text += f" (last: {self.last_bad})"
        text += f", {self.bytes_dropped} bytes dropped"
        if self.fields_ignored:
            text += f", {self.fields_ignored} unknown fields ignored"
        return text


class LineParser:
    """An incremental parser of the line protocol: :meth:`feed` any byte chunks, get the complete lines' readings.

    Lines end in ``\\n`` (``\\r\\n`` tolerated). A line is either numbers separated by commas or whitespace (one
    trailing comma tolerated), named by ``channels`` or else ``a0``, ``a1``, ...; or ``name=value`` pairs (``:``
    also works, as the Arduino plotter writes) separated by commas or whitespace. Empty lines and ``#`` comments
    are skipped silently. Everything else is counted and skipped, never raised: the bytes before the first
    newline (the reader may start mid-line), non-UTF-8 bytes, non-numbers, infinities and NaN, numeric lines
    with the wrong field count, lines longer than ``max_line`` bytes (dropped up to the next newline). Without
    ``channels`` the field count is learned from the first good numeric line, and re-learned when
    ``RELEARN_LINES`` consecutive lines agree on another one (a damaged first line or a reflashed sketch). With
    ``channels``, ``name=value`` fields whose names are not listed are ignored (counted in ``fields_ignored``).
    """

    def __init__(self, channels: Sequence[str] | None = None, max_line: int = MAX_LINE, skip_first: bool = True):
        self.channels: tuple[str, ...] | None = tuple(channels) if channels else None
        self._known = frozenset(self.channels) if self.channels else None
        self.max_line = max_line
        self.lines_ok = 0
        self.lines_bad = 0
        self.bytes_dropped = 0
        self.fields_ignored = 0
        self.last_bad: str | None = None
        self._names: tuple[str, ...] | None = self.channels
        self._candidate = 0
        self._candidate_run = 0
        self.reset(skip_first)

    def reset(self, skip_first: bool = True) -> None:
        """Forget any partial line (after reopening the port); with ``skip_first`` drop up to the next newline.

        The counters and a learned field count are kept.
        """
        self._buf = b""
        self._skipping = skip_first

    @property
    def stats(self) -> ParserStats:
        return ParserStats(self.lines_ok, self.lines_bad, self.bytes_dropped, self.fields_ignored, self.last_bad)

    def feed(self, data: bytes) -> list[Reading]:
        """The readings of the lines that ``data`` completes, in order (partial lines wait for more bytes)."""
        out: list[Reading] = []
        if not data:
            return out
        if self._skipping:
            i = data.find(b"\n")
            if i < 0:
                self.bytes_dropped += len(data)
                return out
            self.bytes_dropped += i + 1
            data = data[i + 1 :]
            self._skipping = False
        buf = self._buf + data if self._buf else data
        lines = buf.split(b"\n")
        rest = lines.pop()
        for raw in lines:
            if len(raw) > self.max_line:
                self._bad(raw, f"overlong, more than {self.max_line} bytes")
                continue
            reading = self._parse(raw)
            if reading is not None:
                out.append(reading)
        if len(rest) > self.max_line:
            self._bad(rest, f"overlong, no newline in {self.max_line} bytes", newline=False)
            rest = b""
            self._skipping = True
        self._buf = rest
        return out

    # ---- one line ------------------------------------------------------------------------------------------
    def _bad(self, raw: bytes, reason: str, newline: bool = True) -> None:
        """Count one bad line (its bytes, and its newline when it had one) and remember it for the status."""
        self.lines_bad += 1
        self.bytes_dropped += len(raw) + newline
        shown = raw[:41].decode("utf-8", "replace").strip()
        if len(shown) > 40:
            shown = shown[:40] + "..."
        self.last_bad = f"{shown!r}: {reason}"

    def _parse(self, raw: bytes) -> Reading | None:
        try:
            text = raw.decode("utf-8").strip()
        except UnicodeDecodeError:
            self._bad(raw, "not UTF-8 text")
            return None
        if not text or text.startswith("#"):
            return None
        if "=" in text or ":" in text:
            return self._parse_pairs(raw, text)
        return self._parse_numbers(raw, text)

    def _parse_numbers(self, raw: bytes, text: str) -> Reading | None:
        if "," in text:
            fields = text.split(",")
            if not fields[-1].strip():
                fields.pop()
        else:
            fields = text.split()
        try:
            values = [float(f) for f in fields]
        except ValueError:
            self._bad(raw, "not a number")
            return None
        if not all(map(math.isfinite, values)):
            self._bad(raw, "not a finite number")
            return None
        names = self._names
        n = len(values)
        if names is None or len(names) != n:
            if self.channels is not None:
                self._bad(raw, f"expected {len(self.channels)} fields ({_listed(self.channels)}), got {n}")
                return None
            if names is not None and not self._relearn(n):
                self._bad(raw, f"expected {len(names)} fields, got {n}")
                return None
            names = self._names = tuple(f"a{i}" for i in range(n))
        self._candidate_run = 0
        self.lines_ok += 1
        return tuple(zip(names, values, strict=True))

    def _relearn(self, n: int) -> bool:
        """Whether ``n`` fields, after enough consecutive lines of that count, become the stream's field count."""
        if n != self._candidate:
            self._candidate, self._candidate_run = n, 0
        self._candidate_run += 1
        return self._candidate_run >= RELEARN_LINES

    def _parse_pairs(self, raw: bytes, text: str) -> Reading | None:
        pairs: list[tuple[str, float]] = []
        tokens = _FIELD_SEP.split(_PAIR_SEP.sub("=", text).strip(", \t"))
        ignored = 0
        for token in tokens:
            name, eq, value_text = token.partition("=")
            if not eq or not _NAME.match(name):
                self._bad(raw, f"{token!r} is not name=value")
                return None
            try:
                value = float(value_text)
            except ValueError:
                self._bad(raw, f"{name}: {value_text!r} is not a number")
                return None
            if not math.isfinite(value):
                self._bad(raw, f"{name}: not a finite number")
                return None
            if self._known is not None and name not in self._known:
                ignored += 1
                continue
            pairs.append((name, value))
        self.fields_ignored += ignored
        self.lines_ok += 1
        return tuple(pairs)


def _listed(names: Sequence[str]) -> str:
    return ", ".join(names) if len(names) <= 4 else f"{names[0]}, ..., {names[-1]}"


# ---- calibration -----------------------------------------------------------------------------------------------
class CalibrationError(DeviceError):
    """A calibration file that cannot be read; the message names the file and the key."""


@dataclass(frozen=True, slots=True)
class ControlRange:
    """One control's raw range: ``raw_min`` maps to 0 and ``raw_max`` to 1 (the other way round with ``invert``),
    values outside clipped.
    """

    raw_min: float
    raw_max: float
    invert: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.raw_min) and math.isfinite(self.raw_max)) or self.raw_min >= self.raw_max:
            raise ValueError(f"raw_min ({self.raw_min}) must be below raw_max ({self.raw_max}), both finite")

    def normalise(self, raw: float) -> float:
        """``raw`` mapped to 0..1."""
        x = (raw - self.raw_min) / (self.raw_max - self.raw_min)
        x = 0.0 if x < 0.0 else 1.0 if x > 1.0 else x
        return 1.0 - x if self.invert else x


@dataclass
class Calibration:
    """Each calibrated control's :class:`ControlRange`; controls it does not list fall back to a default range.

    ``device`` records the spec it was made for (informative only).
    """

    controls: dict[str, ControlRange] = field(default_factory=dict)
    device: str = ""

    def normalise(self, control: str, raw: float, default: ControlRange | None = None) -> float:
        """``raw`` of ``control`` mapped to 0..1 by its range, else by ``default`` (else returned unchanged)."""
        rng = self.controls.get(control, default)
        return raw if rng is None else rng.normalise(raw)

    # ---- the file ------------------------------------------------------------------------------------------
    def to_toml(self) -> str:
        """The calibration as the text of a version-1 calibration file."""
        lines = [
            "# facepuppet serial calibration: raw_min maps to 0, raw_max to 1 (reversed when invert = true)",
            f"version = {CALIBRATION_VERSION}",
        ]
        if self.device:
            lines.append(f"device = {_toml_string(self.device)}")
        for name, rng in self.controls.items():
            lines += [
                "",
                f"[controls.{_toml_key(name)}]",
                f"raw_min = {_toml_float(rng.raw_min)}",
                f"raw_max = {_toml_float(rng.raw_max)}",
                f"invert = {'true' if rng.invert else 'false'}",
            ]
        return "\n".join(lines) + "\n"

    def save(self, path: str | Path) -> None:
        """Write the calibration file (UTF-8), replacing any file there."""
        Path(path).write_text(self.to_toml(), encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path) -> Calibration:
        """Read a calibration file; a missing, malformed or too new file is a CalibrationError naming it."""
        path = Path(path)
        try:
            text = path.read_bytes().decode("utf-8")
        except FileNotFoundError:
            raise CalibrationError(
                f"{path}: no such calibration file (make one with facepuppet calibrate)"
            ) from None
        except UnicodeDecodeError:
            raise CalibrationError(f"{path}: not a calibration file (not UTF-8 text)") from None
        except OSError as exc:
            raise CalibrationError(f"{path}: cannot read the calibration: {exc.strerror or exc}") from None
        return cls.from_toml(text, str(path))

    @classmethod
    def from_toml(cls, text: str, source: str = "<calibration>") -> Calibration:
        """Parse a calibration file's text; errors name ``source`` and the offending key."""

        def fail(key: str, message: str) -> CalibrationError:
            return CalibrationError(f"{source}: {key}: {message}")

        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise CalibrationError(f"{source}: not valid TOML: {exc}") from None
        unknown = sorted(set(doc) - {"version", "device", "controls"})
        if unknown:
            raise fail(unknown[0], "unknown key (expected version, device, controls)")
        if "version" not in doc:
            raise fail("version", "missing (is this a facepuppet calibration file?)")
        version = doc["version"]
        if not isinstance(version, int) or isinstance(version, bool) or version < 1:
            raise fail("version", f"expected a positive integer, got {version!r}")
        if version > CALIBRATION_VERSION:
            raise fail(
                "version",
                f"{version} is newer than this facepuppet reads ({CALIBRATION_VERSION}); upgrade facepuppet",
            )
        device = doc.get("device", "")
        if not isinstance(device, str):
            raise fail("device", f"expected a string, got {device!r}")
        table = doc.get("controls", {})
        if not isinstance(table, dict):
            raise fail("controls", "expected a table of controls ([controls.NAME])")
        controls: dict[str, ControlRange] = {}
        for name, entry in table.items():
            key = f"controls.{_toml_key(name)}"
            if not isinstance(entry, dict):
                raise fail(key, "expected a table with raw_min, raw_max and invert")
            extra = sorted(set(entry) - {"raw_min", "raw_max", "invert"})
            if extra:
                raise fail(f"{key}.{extra[0]}", "unknown key (expected raw_min, raw_max, invert)")
            values = []
            for k in ("raw_min", "raw_max"):
                if k not in entry:
                    raise fail(f"{key}.{k}", "missing")
                v = entry[k]
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                    raise fail(f"{key}.{k}", f"expected a finite number, got {v!r}")
                values.append(float(v))
            invert = entry.get("invert", False)
            if not isinstance(invert, bool):
                raise fail(f"{key}.invert", f"expected true or false, got {invert!r}")
            if values[0] >= values[1]:
                raise fail(f"{key}.raw_max", f"must be above raw_min ({values[0]:g}), got {values[1]:g}")
            controls[name] = ControlRange(values[0], values[1], invert)
        return cls(controls, device)


def _toml_string(s: str) -> str:
    """A TOML basic string (escapes what TOML requires: quote, backslash, control characters)."""
    out = ['"']
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def _toml_key(name: str) -> str:
    return name if re.fullmatch(r"[A-Za-z0-9_-]+", name) else _toml_string(name)


def _toml_float(x: float) -> str:
    text = repr(float(x))
    return text if any(c in text for c in ".e") else text + ".0"


class Calibrator:
    """Watches raw values and records each control's minimum and maximum, for ``facepuppet calibrate``
    ("move every sensor through its whole range").
    """

    def __init__(self) -> None:
        self.minimum: dict[str, float] = {}
        self.maximum: dict[str, float] = {}
        self.samples: dict[str, int] = {}

    def add(self, control: str, raw: float) -> None:
        """Record one raw value of one control."""
        if control in self.samples:
            self.samples[control] += 1
            if raw < self.minimum[control]:
                self.minimum[control] = raw
            elif raw > self.maximum[control]:
                self.maximum[control] = raw
        else:
            self.samples[control] = 1
            self.minimum[control] = self.maximum[control] = raw

    def add_reading(self, reading: Iterable[tuple[str, float]]) -> None:
        """Record every value of one parsed line."""
        for control, raw in reading:
            self.add(control, raw)

    @property
    def ranges(self) -> dict[str, tuple[float, float]]:
        """Each seen control's ``(min, max)`` so far, in the order they first appeared."""
        return {c: (self.minimum[c], self.maximum[c]) for c in self.samples}

    def unmoved(self, min_span: float = 1.0) -> list[str]:
        """The controls whose range spans less than ``min_span`` raw units (they were not moved, or are dead)."""
        return [c for c, (lo, hi) in self.ranges.items() if hi - lo < min_span]

    def calibration(
        self,
        margin: float = 0.02,
        min_span: float = 1.0,
        invert: Iterable[str] = (),
        base: Calibration | None = None,
        device: str = "",
    ) -> Calibration:
        """The recorded ranges as a Calibration, each narrowed by ``margin`` (a fraction of its span, at each end)
        so that 0 and 1 stay reachable; unmoved controls (see :meth:`unmoved`) are left out (they fall back to
        the device's default range). ``invert`` names controls to reverse; ``base`` keeps an earlier
        calibration's invert flags and its controls that were not seen now.
        """
        inverted = set(invert)
        controls = dict(base.controls) if base else {}
        for c, (lo, hi) in self.ranges.items():
            if hi - lo < min_span:
                continue
            pad = (hi - lo) * margin
            flip = c in inverted or (base is not None and c in base.controls and base.controls[c].invert)
            controls[c] = ControlRange(lo + pad, hi - pad, flip)
        return Calibration(controls, device or (base.device if base else ""))
