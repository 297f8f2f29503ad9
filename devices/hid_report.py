"""Declarative HID input-report layouts: decode raw report bytes into named, normalised control values.

A layout is data, not code: each field says where it sits in the report (a byte and bit, or a bit offset), how
wide it is, its signedness and logical range, and what kind of control it is. Layouts are read from TOML profiles
(``devices/profiles/hid/*.toml``) so that supporting a new device is writing a file, not a driver. This module is
pure: it never touches hidapi, so the decoding is tested with real report bytes alone.

Conventions, shared with the gamepad backend so that one pad reads the same through either:

- ``axis`` values are -1..1 (the logical minimum is -1), Y axes positive *down* as HID and SDL report them;
- ``trigger``, ``fader`` and ``flex`` values are 0..1;
- ``button`` values are 0 or 1;
- a ``hat`` (a 0-7 direction, 0 = north, clockwise, anything else = released) becomes two controls,
  ``NAMEx`` and ``NAMEy``, each -1, 0 or 1, with north = y -1 (down positive, like the sticks).

Byte offsets count from the first byte hidapi returns: for a device with numbered reports byte 0 is the report id
(so documented layouts such as the DualShock 4's "LX at byte 1" are written as they are documented); for a device
without report ids byte 0 is the first data byte.
"""

from __future__ import annotations

import functools
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any, NamedTuple

from devices.base import ProfileError
from puppet.errors import read_user_text

KINDS = ("axis", "trigger", "fader", "flex", "button", "hat")
"""Field kinds: ``axis`` -> -1..1; ``trigger``, ``fader``, ``flex`` -> 0..1; ``button`` -> 0/1; ``hat`` -> x/y."""

DEFAULT_BITS = {"button": 1, "hat": 4}
HAT_DIRECTIONS: tuple[tuple[int, int], ...] = (
    (0, -1), (1, -1), (1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1),
)  # fmt: skip
"""(x, y) of hat positions 0-7: north, north-east, ... clockwise; y is positive down."""

PROFILE_DIR = Path(str(files("devices").joinpath("profiles", "hid")))
"""Where the built-in profiles live."""

_PROFILE_KEYS = {"name", "description", "source", "confidence", "vendor_id", "product_ids", "reports"}
_REPORT_KEYS = {"id", "length", "fields"}
_FIELD_KEYS = {
    "name", "kind", "byte", "bit", "bit_offset", "bits", "signed", "logical_min", "logical_max", "invert", "usage",
}  # fmt: skip


class Reading(NamedTuple):
    """One changed control from a decoded report: its name, normalised value and event kind."""

    control: str
    value: float
    kind: str  # "continuous" or "button", as in ControlEvent.kind


@dataclass(frozen=True)
class HidField:
    """One field of an input report: ``bits`` bits from ``bit_offset`` (little-endian, as HID packs them)."""

    name: str
    kind: str
    bit_offset: int
    bits: int
    signed: bool = False
    logical_min: int = 0
    logical_max: int = 255
    invert: bool = False
    usage: str = ""

    @property
    def controls(self) -> tuple[str, ...]:
        """The control names this field produces (a hat makes two)."""
        return (self.name + "x", self.name + "y") if self.kind == "hat" else (self.name,)

    @property
    def end_bit(self) -> int:
        return self.bit_offset + self.bits

    def raw(self, data: bytes) -> int:
        """The field's integer value in ``data`` (two's complement when signed)."""
        first = self.bit_offset >> 3
        last = (self.end_bit + 7) >> 3
        value = (int.from_bytes(data[first:last], "little") >> (self.bit_offset & 7)) & ((1 << self.bits) - 1)
        if self.signed and value >> (self.bits - 1):
            value -= 1 << self.bits
        return value

    def normalise(self, raw: int) -> tuple[float, ...]:
        """The raw value as control values: one for most kinds, (x, y) for a hat."""
        if self.kind == "hat":
            d = raw - self.logical_min
            return tuple(float(c) for c in HAT_DIRECTIONS[d]) if 0 <= d < 8 else (0.0, 0.0)
        if self.kind == "button":
            on = raw != 0
            return (float(on != self.invert),)
        u = (raw - self.logical_min) / (self.logical_max - self.logical_min)
        u = min(1.0, max(0.0, u))
        if self.invert:
            u = 1.0 - u
        return (2.0 * u - 1.0,) if self.kind == "axis" else (u,)


@dataclass(frozen=True)
class ReportLayout:
    """The fields of one input report; ``report_id`` is None for a device without numbered reports."""

    report_id: int | None
    length: int
    fields: tuple[HidField, ...]


@dataclass(frozen=True)
class HidProfile:
    """A device's input reports, where its format comes from, and the VID/PIDs it is chosen for."""

    name: str
    description: str
    reports: tuple[ReportLayout, ...]
    vendor_id: int | None = None
    product_ids: tuple[int, ...] = ()
    source: str = ""
    confidence: str = ""
    path: str = ""

    @property
    def numbered(self) -> bool:
        """Whether the device uses report ids (the first byte of every report)."""
        return self.reports[0].report_id is not None

    @property
    def max_length(self) -> int:
        return max(r.length for r in self.reports)

    def matches(self, vendor_id: int, product_id: int) -> bool:
        """Whether this profile is meant for the device with these USB ids."""
        return self.vendor_id == vendor_id and product_id in self.product_ids

    def controls(self) -> list[str]:
        """Every control name the profile can emit, in report order."""
        seen: dict[str, None] = {}
        for report in self.reports:
            for f in report.fields:
                seen.update(dict.fromkeys(f.controls))
        return list(seen)


class ReportDecoder:
    """Decodes a device's reports against a profile and reports only what changed since the last report.

    The first report after :meth:`reset` reports every field, so a consumer learns the resting state of each
    control. Reports with an unknown id, or too short for their layout, are counted in ``dropped`` and skipped.
    """

    def __init__(self, profile: HidProfile) -> None:
        self.profile = profile
        self._by_id = {r.report_id: r for r in profile.reports}
        self._last: dict[tuple[int | None, str], int] = {}
        self.dropped = 0

    def reset(self) -> None:
        """Forget the last values (after a reconnect), so that the next report reports every field."""
        self._last.clear()

    def decode(self, data: bytes | bytearray | Sequence[int]) -> list[Reading]:
        """The controls whose value changed in this report, normalised."""
        data = bytes(data)
        if not data:
            return []
        rid = data[0] if self.profile.numbered else None
        layout = self._by_id.get(rid)
        if layout is None or len(data) < layout.length:
            self.dropped += 1
            return []
        out: list[Reading] = []
        for f in layout.fields:
            raw = f.raw(data)
            key = (rid, f.name)
            if self._last.get(key) == raw:
                continue
            self._last[key] = raw
            kind = "button" if f.kind == "button" else "continuous"
            out.extend(Reading(c, v, kind) for c, v in zip(f.controls, f.normalise(raw), strict=True))
        return out


# ---- loading ------------------------------------------------------------------------------------------------


def _int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _field(file: str, where: str, d: Any, report_id: int | None, length: int | None) -> HidField:
    def fail(key: str, problem: str, fix: str) -> ProfileError:
        return ProfileError(f"{file}: {where}.{key}: {problem}; {fix}")

    if not isinstance(d, dict):
        raise ProfileError(f"{file}: {where}: expected a table of field keys; write it as [[reports.fields]]")
    unknown = sorted(set(d) - _FIELD_KEYS)
    if unknown:
        raise fail(unknown[0], "unknown key", f"use only {', '.join(sorted(_FIELD_KEYS))}")
    name = d.get("name")
    if not isinstance(name, str) or not name.strip() or name != name.strip().lower() or " " in name:
        raise fail(
            "name", f"{name!r} is not a control name", 'give a lower-case name without spaces, e.g. name = "leftx"'
        )
    where = f"{where} ({name!r})"
    kind = d.get("kind")
    if kind not in KINDS:
        raise fail("kind", f"{kind!r} is not a field kind", f"use one of {', '.join(KINDS)}")
    for key in ("signed", "invert"):
        if key in d and not isinstance(d[key], bool):
            raise fail(key, f"{d[key]!r} is not true or false", f"write {key} = true or {key} = false")
    usage = d.get("usage", "")
    if not isinstance(usage, str):
        raise fail("usage", f"{usage!r} is not a string", 'write e.g. usage = "Generic Desktop: X"')

    bits = d.get("bits", DEFAULT_BITS.get(kind, 8))
    if not _int(bits) or not 1 <= bits <= 32:
        raise fail("bits", f"{bits!r} is out of range", "give a field width of 1 to 32 bits")
    if "bit_offset" in d:
        if "byte" in d or "bit" in d:
            raise fail("bit_offset", "given together with byte/bit", "give either byte (and bit) or bit_offset")
        offset = d["bit_offset"]
        if not _int(offset) or offset < 0:
            raise fail("bit_offset", f"{offset!r} is not a bit position", "give a non-negative integer")
    else:
        byte, bit = d.get("byte"), d.get("bit", 0)
        if byte is None:
            raise fail("byte", "missing", "give the field's byte offset (byte = N) or its bit_offset")
        if not _int(byte) or byte < 0:
            raise fail("byte", f"{byte!r} is not a byte offset", "give a non-negative integer")
        if not _int(bit) or not 0 <= bit <= 7:
            raise fail("bit", f"{bit!r} is out of range", "give the bit within the byte, 0 (lowest) to 7")
        offset = 8 * byte + bit
    where_key = "bit_offset" if "bit_offset" in d else "byte"
    if report_id is not None and offset < 8:
        raise fail(
            where_key,
            "the field overlaps byte 0, which holds the report id",
            "data starts at byte 1 in a numbered report",
        )
    if length is not None and offset + bits > 8 * length:
        raise fail(
            where_key,
            f"bits {offset}..{offset + bits - 1} lie beyond the report's length of {length} bytes",
            "check the offset, or raise the report's length",
        )

    signed = bool(d.get("signed", False))
    lo_bound, hi_bound = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    if kind == "hat":
        if bits < 3:
            raise fail("bits", f"a hat needs at least 3 bits, got {bits}", "hats are usually bits = 4")
        default_lo, default_hi = 0, 7
    elif kind == "button":
        default_lo, default_hi = 0, 1
    else:
        default_lo, default_hi = lo_bound, hi_bound
    lo = d.get("logical_min", default_lo)
    hi = d.get("logical_max", default_hi)
    for key, value in (("logical_min", lo), ("logical_max", hi)):
        if not _int(value) or not lo_bound <= value <= hi_bound:
            raise fail(
                key,
                f"{value!r} does not fit a {'signed' if signed else 'unsigned'} {bits}-bit field",
                f"give a value in {lo_bound}..{hi_bound}, or fix bits/signed",
            )
    if lo >= hi:
        raise fail("logical_max", f"{hi} is not above logical_min {lo}", "give logical_min < logical_max")
    return HidField(name, kind, offset, bits, signed, lo, hi, bool(d.get("invert", False)), usage)


def _report(file: str, where: str, d: Any) -> ReportLayout:
    if not isinstance(d, dict):
        raise ProfileError(f"{file}: {where}: expected a table; write each report as [[reports]]")
    unknown = sorted(set(d) - _REPORT_KEYS)
    if unknown:
        raise ProfileError(
            f"{file}: {where}.{unknown[0]}: unknown key; use only {', '.join(sorted(_REPORT_KEYS))}"
        )
    rid = d.get("id")
    if rid is not None and (not _int(rid) or not 1 <= rid <= 255):
        raise ProfileError(
            f"{file}: {where}.id: {rid!r} is not a report id; give 1..255 (0 means no id: leave it out)"
        )
    length = d.get("length")
    if length is not None and (not _int(length) or length < 1):
        raise ProfileError(f"{file}: {where}.length: {length!r} is not a length; give the report size in bytes")
    raw_fields = d.get("fields")
    if not isinstance(raw_fields, list) or not raw_fields:
        raise ProfileError(f"{file}: {where}.fields: no fields; add at least one [[reports.fields]] table")
    fields = [_field(file, f"{where}.fields[{i}]", f, rid, length) for i, f in enumerate(raw_fields)]

    ordered = sorted(fields, key=lambda f: f.bit_offset)
    for i, b in enumerate(ordered[1:], 1):
        a = max(ordered[:i], key=lambda f: f.end_bit)  # the field reaching furthest so far
        if b.bit_offset < a.end_bit:
            raise ProfileError(
                f"{file}: {where}.fields: {b.name!r} (bits {b.bit_offset}..{b.end_bit - 1}) overlaps {a.name!r} "
                f"(bits {a.bit_offset}..{a.end_bit - 1}); fix the byte/bit offsets or the widths"
            )
    names: dict[str, str] = {}
    for f in fields:
        for c in f.controls:
            if c in names:
                raise ProfileError(
                    f"{file}: {where}.fields: control {c!r} of {f.name!r} is also made by {names[c]!r}; "
                    "give every field its own name"
                )
            names[c] = f.name
    needed = (max(f.end_bit for f in fields) + 7) // 8
    return ReportLayout(rid, length if length is not None else needed, tuple(fields))


def parse_profile(data: dict[str, Any], file: str = "<profile>") -> HidProfile:
    """A profile from parsed TOML; ``file`` names it in errors."""
    unknown = sorted(set(data) - _PROFILE_KEYS)
    if unknown:
        raise ProfileError(f"{file}: {unknown[0]}: unknown key; use only {', '.join(sorted(_PROFILE_KEYS))}")
    stem = Path(file).stem
    name = data.get("name", stem)
    if not isinstance(name, str) or not name:
        raise ProfileError(f'{file}: name: {name!r} is not a name; write e.g. name = "{stem}"')
    texts = {}
    for key in ("description", "source", "confidence"):
        value = data.get(key, "")
        if not isinstance(value, str):
            raise ProfileError(f"{file}: {key}: {value!r} is not a string; write it in quotes")
        texts[key] = value
    vid = data.get("vendor_id")
    if vid is not None and (not _int(vid) or not 0 <= vid <= 0xFFFF):
        raise ProfileError(f"{file}: vendor_id: {vid!r} is not a USB vendor id; write e.g. vendor_id = 0x054c")
    pids = data.get("product_ids", [])
    if not isinstance(pids, list) or not all(_int(p) and 0 <= p <= 0xFFFF for p in pids):
        raise ProfileError(f"{file}: product_ids: {pids!r} is not a list of USB product ids; write e.g. [0x05c4]")
    if pids and vid is None:
        raise ProfileError(f"{file}: vendor_id: missing while product_ids are given; add vendor_id = 0x....")
    raw_reports = data.get("reports")
    if not isinstance(raw_reports, list) or not raw_reports:
        raise ProfileError(
            f"{file}: reports: no input reports; add a [[reports]] table with its [[reports.fields]]"
        )
    reports = tuple(_report(file, f"reports[{i}]", r) for i, r in enumerate(raw_reports))
    numbered = [r.report_id is not None for r in reports]
    if any(numbered) and not all(numbered):
        i = numbered.index(False)
        raise ProfileError(
            f"{file}: reports[{i}].id: missing while other reports have ids; a device either numbers all its "
            "reports or none: give every report its id"
        )
    if not any(numbered) and len(reports) > 1:
        raise ProfileError(f"{file}: reports[1].id: several reports need report ids; give each report its id")
    ids = [r.report_id for r in reports]
    for i, rid in enumerate(ids):
        if rid is not None and ids.index(rid) != i:
            raise ProfileError(f"{file}: reports[{i}].id: report id {rid:#04x} is defined twice; merge the two")
    return HidProfile(
        name=name,
        description=texts["description"],
        reports=reports,
        vendor_id=vid,
        product_ids=tuple(pids),
        source=texts["source"],
        confidence=texts["confidence"],
        path=file,
    )


def load_profile(path: str | Path) -> HidProfile:
    """Read one TOML profile; a syntax or layout error is a ProfileError naming the file."""
    path = Path(path)
    text = read_user_text(path, "HID profile", missing="cannot read the profile: no such file", kind=ProfileError)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{path.name}: not valid TOML: {exc}") from None
    return parse_profile(data, path.name)


def load_profiles(directory: str | Path | None = None) -> dict[str, HidProfile]:
    """Every profile in a directory (the built-in ones by default), by name."""
    if directory is None:
        return dict(_builtin_profiles())
    return _load_dir(Path(directory))


@functools.cache
def _builtin_profiles() -> tuple[tuple[str, HidProfile], ...]:
    return tuple(_load_dir(PROFILE_DIR).items())


def _load_dir(directory: Path) -> dict[str, HidProfile]:
    out: dict[str, HidProfile] = {}
    for file in sorted(directory.glob("*.toml")):
        profile = load_profile(file)
        if profile.name in out:
            raise ProfileError(
                f"{file.name}: name: {profile.name!r} is also the name of another profile; rename one"
            )
        out[profile.name] = profile
    return out


def find_profile(name: str, profiles: dict[str, HidProfile] | None = None) -> HidProfile:
    """A profile by name, or by the path of a ``.toml`` file; an unknown name lists the known ones."""
    if name.endswith(".toml"):
        return load_profile(name)
    profiles = load_profiles() if profiles is None else profiles
    if name in profiles:
        return profiles[name]
    known = ", ".join(sorted(profiles)) or "none"
    raise ProfileError(f"no HID profile named {name!r}; known: {known} (or give the path of a .toml profile)")


def profile_for(
    vendor_id: int, product_id: int, profiles: dict[str, HidProfile] | None = None
) -> HidProfile | None:
    """The one profile made for this VID/PID (None when there is none); several are a ProfileError."""
    profiles = load_profiles() if profiles is None else profiles
    hits = [p for p in profiles.values() if p.matches(vendor_id, product_id)]
    if len(hits) > 1:
        names = ", ".join(p.name for p in hits)
        raise ProfileError(
            f"{vendor_id:04x}:{product_id:04x} matches several HID profiles ({names}); choose one with ?profile="
        )
    return hits[0] if hits else None
