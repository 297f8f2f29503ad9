"""MIDI controller profiles: TOML files that give each physical control of a known controller a friendly name.

A profile says which message each control sends (a CC, a note, an NRPN, pitch bend, pressure), how to read it
(7- or 14-bit, absolute or one of the relative-encoder encodings, a button), and which port names it is for, so
that ``midi://nanoKONTROL2`` emits ``fader1`` rather than ``cc0``. The files live in ``devices/profiles/midi/``;
this module is pure (stdlib only) so that the parser and its tests need no MIDI library. A file looks like::

    name = "Korg nanoKONTROL2"
    match = ["nanoKONTROL2"]          # port-name substrings, case-insensitive; [] = only by profile=ID
    # channel = 1                     # optional: the channel every control listens on (1-16; default any)
    # nrpn = false                    # optional: read CC 98-101/6/38 as plain CCs instead of NRPN/RPN

    [controls]
    fader1 = { cc = 0 }                             # 7-bit absolute, value 0..1
    big = { cc = 1, bits = 14 }                     # MSB CC 1 + LSB CC 33, value 0..1 in 16384 steps
    solo1 = { cc = 32, kind = "button" }            # value/127, every edge counts
    enc1 = { cc = 16, relative = "twos_complement" }  # signed steps
    pad1 = { note = 36 }                            # velocity/127 on note-on, 0 on note-off
    cutoff = { nrpn = 300 }                         # 14-bit NRPN (bits = 7 reads only the data MSB)
    bend = { pitchbend = true }                     # -1..1 (unipolar = true: 0..1)
    squeeze = { pressure = true }                   # channel pressure, 0..1
    pad1_at = { aftertouch = 36 }                   # polyphonic aftertouch of note 36, 0..1

Any control may also say ``channel = N`` (1-16) to listen on that channel only.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from importlib.resources import files
from pathlib import Path

from devices.base import ProfileError
from devices.events import STATUS
from puppet.errors import read_user_text

PROFILE_DIR = Path(str(files("devices").joinpath("profiles", "midi")))
"""Where the shipped profiles are; ``profile=ID`` names a file here by its stem."""

RELATIVE_ENCODINGS = ("twos_complement", "binary_offset", "sign_magnitude")
"""Relative-encoder encodings: 1..63 up / 127..65 down; 65.. up / 63.. down (64 = none); bit 6 the sign."""

SOURCES = ("cc", "note", "nrpn", "pitchbend", "pressure", "aftertouch")
"""The kinds of message a control can be; each control entry names exactly one."""

KINDS = {
    "cc": ("continuous", "button", "relative"),
    "note": ("button",),
    "nrpn": ("continuous", "button"),
    "pitchbend": ("continuous",),
    "pressure": ("continuous",),
    "aftertouch": ("continuous",),
}
"""The event kinds each source may have (the first is its default)."""

NRPN_SELECT_CCS = (98, 99, 100, 101)
"""CCs that select an NRPN/RPN parameter; a profile may name them only with ``nrpn = false``."""

_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")
_TOP_KEYS = ("name", "match", "description", "channel", "nrpn", "controls")
_CONTROL_KEYS = (*SOURCES, "channel", "kind", "bits", "relative", "unipolar")
_RANGES = {"cc": 127, "note": 127, "nrpn": 16383, "aftertouch": 127}


@dataclass(frozen=True, slots=True)
class MidiControl:
    """One physical control: its friendly ``name``, the message that carries it and how to read it.

    ``source`` is one of :data:`SOURCES`; ``number`` the CC, note or NRPN parameter number (None for pitch bend
    and channel pressure); ``channel`` 1-16 or None for any; ``bits`` 14 for a CC 0-31 paired with CC n+32 or
    a full NRPN value; ``relative`` an encoding from :data:`RELATIVE_ENCODINGS` (kind ``"relative"``).
    """

    name: str
    source: str
    number: int | None = None
    channel: int | None = None
    kind: str = "continuous"
    bits: int = 7
    relative: str | None = None
    unipolar: bool = False


@dataclass(frozen=True)
class MidiProfile:
    """A controller's profile: ``id`` (the file's stem), display ``name``, port-name ``match`` substrings and
    its ``controls``; ``nrpn`` False reads CC 98-101/6/38 as plain CCs."""

    id: str
    name: str
    match: tuple[str, ...]
    controls: tuple[MidiControl, ...]
    nrpn: bool = True
    description: str = ""
    path: str = ""

    def control(self, name: str) -> MidiControl:
        """The control with this friendly name (KeyError when there is none)."""
        for c in self.controls:
            if c.name == name:
                return c
        raise KeyError(name)

    def matches(self, port_name: str) -> int:
        """How well this profile fits a port name: the length of its longest matching substring, 0 for none."""
        low = port_name.lower()
        return max((len(m) for m in self.match if m.lower() in low), default=0)


# ---- loading ---------------------------------------------------------------------------------------------
def _fail(path: str, key: str, problem: str, fix: str) -> ProfileError:
    where = f"{path}: {key}" if key else path
    return ProfileError(f"{where}: {problem}; {fix}")


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def parse_profile(data: dict, path: str = "<profile>", profile_id: str | None = None) -> MidiProfile:
    """Validate a profile's parsed TOML ``data`` (as from :func:`tomllib.loads`) into a :class:`MidiProfile`.

    Every problem is a :class:`ProfileError` naming ``path``, the key and a fix.
    """
    pid = profile_id or Path(path).stem
    for key in data:
        if key not in _TOP_KEYS:
            raise _fail(path, key, "is not a profile key", f"use only {', '.join(_TOP_KEYS)} at the top level")
    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        raise _fail(path, "name", "is missing or not a string", 'write e.g. name = "Korg nanoKONTROL2"')
    match = data.get("match")
    if match is None:
        raise _fail(path, "match", "is missing", 'write the port-name substrings, e.g. match = ["nanoKONTROL2"]')
    if not isinstance(match, list) or not all(isinstance(m, str) and m.strip() for m in match):
        raise _fail(
            path, "match", f"must be a list of non-empty strings, got {match!r}", 'write e.g. match = ["MIDI Mix"]'
        )
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _fail(path, "description", "must be a string", 'write description = "..." or leave it out')
    nrpn = data.get("nrpn", True)
    if not isinstance(nrpn, bool):
        raise _fail(path, "nrpn", f"must be true or false, got {nrpn!r}", "write nrpn = false or leave it out")
    channel = _channel(data.get("channel"), path, "channel")
    controls_raw = data.get("controls")
    if not isinstance(controls_raw, dict) or not controls_raw:
        raise _fail(path, "controls", "is missing or empty", "add a [controls] table, e.g. fader1 = { cc = 0 }")

    controls: list[MidiControl] = []
    claimed: dict[tuple[str, int | None, int | None], tuple[str, bool]] = {}  # message -> (control, as its LSB)
    for cname, entry in controls_raw.items():
        control = _parse_control(cname, entry, path, channel, nrpn)
        keys = [(control.source, control.channel, control.number, False)]
        if control.source == "cc" and control.bits == 14:
            keys.append(("cc", control.channel, control.number + 32, True))
        for source, ch, number, as_lsb in keys:
            what = f"{source} {number}" if number is not None else source
            other, other_lsb = claimed.get((source, ch, number), (None, False))
            if other is not None:
                if as_lsb:
                    problem = f"is 14-bit, so it also takes {what} (its LSB), which controls.{other} uses"
                    raise _fail(
                        path, f"controls.{cname}.bits", problem, f"remove bits = 14 or move controls.{other}"
                    )
                if other_lsb:
                    raise _fail(
                        path,
                        f"controls.{cname}.{source}",
                        f"{what} is the LSB of the 14-bit controls.{other}",
                        f"pick another number or remove bits = 14 from controls.{other}",
                    )
                raise _fail(
                    path,
                    f"controls.{cname}.{source}",
                    f"{what} is already controls.{other}",
                    "give each control its own message (or a channel = N to tell them apart)",
                )
            claimed[(source, ch, number)] = (cname, as_lsb)
        controls.append(control)
    return MidiProfile(pid, name.strip(), tuple(match), tuple(controls), nrpn, description, path)


def _channel(value: object, path: str, key: str) -> int | None:
    if value is None:
        return None
    if not _is_int(value) or not 1 <= value <= 16:
        raise _fail(path, key, f"{value!r} is not a MIDI channel", "write a channel from 1 to 16, or leave it out")
    return int(value)


def _parse_control(cname: str, entry: object, path: str, default_channel: int | None, nrpn: bool) -> MidiControl:
    key = f"controls.{cname}"
    if not _NAME_RE.match(cname) or cname == STATUS:
        raise _fail(
            path,
            key,
            "is not a usable control name",
            "use letters, digits, _ . - and start with a letter, e.g. fader1",
        )
    if not isinstance(entry, dict):
        raise _fail(path, key, f"must be a table, got {entry!r}", f"write e.g. {cname} = {{ cc = 7 }}")
    for k in entry:
        if k not in _CONTROL_KEYS:
            raise _fail(path, f"{key}.{k}", "is not a control key", f"use only {', '.join(_CONTROL_KEYS)}")
    sources = [s for s in SOURCES if s in entry]
    if not sources:
        raise _fail(
            path,
            key,
            f"says none of {', '.join(SOURCES)}",
            f"add the message it sends, e.g. {cname} = {{ cc = 7 }}",
        )
    if len(sources) > 1:
        raise _fail(
            path, key, f"has both {sources[0]} and {sources[1]}", "keep the one message this control sends"
        )
    source = sources[0]
    raw = entry[source]
    number: int | None
    if source in ("pitchbend", "pressure"):
        if raw is not True:
            raise _fail(
                path, f"{key}.{source}", f"must be true, got {raw!r}", f"write {cname} = {{ {source} = true }}"
            )
        number = None
    else:
        top = _RANGES[source]
        if not _is_int(raw) or not 0 <= raw <= top:
            raise _fail(
                path, f"{key}.{source}", f"{raw!r} is not a {source} number", f"write a number from 0 to {top}"
            )
        number = int(raw)
        if source == "cc" and nrpn and number in NRPN_SELECT_CCS:
            raise _fail(
                path,
                f"{key}.cc",
                f"{number} selects NRPN/RPN parameters",
                "set nrpn = false at the top of the file to read CC 98-101 as plain controls",
            )
    channel = _channel(entry.get("channel"), path, f"{key}.channel")
    if channel is None:
        channel = default_channel

    relative = entry.get("relative")
    if relative is not None:
        if source != "cc":
            raise _fail(path, f"{key}.relative", "only a CC can be a relative encoder", "remove relative")
        if relative not in RELATIVE_ENCODINGS:
            raise _fail(
                path,
                f"{key}.relative",
                f"{relative!r} is not an encoding",
                f"write one of {', '.join(RELATIVE_ENCODINGS)}",
            )
    allowed = KINDS[source]
    kind = entry.get("kind", "relative" if relative else allowed[0])
    if kind not in allowed:
        raise _fail(
            path,
            f"{key}.kind",
            f"{kind!r} is not a kind a {source} can have",
            f"write one of {', '.join(allowed)}",
        )
    if kind == "relative" and relative is None:
        raise _fail(
            path, f"{key}.kind", "a relative control needs its encoding", 'add relative = "twos_complement"'
        )
    if relative is not None and kind != "relative":
        raise _fail(path, f"{key}.kind", f"a relative encoder cannot be {kind!r}", "remove kind (it is relative)")

    bits = entry.get("bits", 14 if source == "nrpn" else 7)
    if bits not in (7, 14) or not _is_int(bits):
        raise _fail(path, f"{key}.bits", f"{bits!r} is not 7 or 14", "write bits = 14 or leave it out (7)")
    if bits == 14:
        if source not in ("cc", "nrpn"):
            raise _fail(path, f"{key}.bits", f"a {source} has no 14-bit form here", "remove bits")
        if source == "cc" and number is not None and number > 31:
            raise _fail(
                path,
                f"{key}.bits",
                f"a 14-bit CC is an MSB 0-31 (its LSB is n+32), not {number}",
                "use the MSB's number",
            )
        if relative is not None:
            raise _fail(path, f"{key}.bits", "a relative encoder is 7-bit", "remove bits = 14")
    unipolar = entry.get("unipolar", False)
    if not isinstance(unipolar, bool):
        raise _fail(path, f"{key}.unipolar", f"must be true or false, got {unipolar!r}", "write unipolar = true")
    if unipolar and source != "pitchbend":
        raise _fail(path, f"{key}.unipolar", "only pitch bend has a unipolar form", "remove unipolar")
    return MidiControl(cname, source, number, channel, kind, int(bits), relative, unipolar)


def load_profile_file(path: str | Path) -> MidiProfile:
    """Read and validate one profile file (ProfileError naming the file when it is missing or wrong)."""
    p = Path(path)
    try:
        mtime = p.stat().st_mtime_ns
    except OSError as exc:
        raise _fail(str(p), "", f"cannot be read ({exc.strerror or exc})", "check the path") from None
    return _load_cached(str(p), mtime)


@lru_cache(maxsize=64)
def _load_cached(path: str, mtime_ns: int) -> MidiProfile:
    text = read_user_text(path, "MIDI profile", kind=ProfileError)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise _fail(path, "", f"is not valid TOML ({exc})", "fix the syntax there") from None
    return parse_profile(data, path)


def profile_ids(directory: str | Path = PROFILE_DIR) -> list[str]:
    """The ids (file stems) of the profiles in ``directory``, sorted."""
    d = Path(directory)
    return sorted(p.stem for p in d.glob("*.toml")) if d.is_dir() else []


def load_profiles(directory: str | Path = PROFILE_DIR) -> list[MidiProfile]:
    """Every profile in ``directory``, sorted by id; one broken file is a ProfileError naming it."""
    return [load_profile_file(Path(directory) / f"{pid}.toml") for pid in profile_ids(directory)]


def load_profile(ref: str | Path, directory: str | Path = PROFILE_DIR) -> MidiProfile:
    """The profile ``ref`` names: a shipped profile's id (``nanokontrol2``) or the path of a ``.toml`` file."""
    text = str(ref)
    if isinstance(ref, Path) or text.endswith(".toml") or "/" in text or "\\" in text:
        return load_profile_file(text)
    path = Path(directory) / f"{text}.toml"
    if not path.is_file():
        known = ", ".join(profile_ids(directory)) or "none"
        raise ProfileError(f"no MIDI profile {text!r}; known: {known} (or give the path of a .toml file)")
    return load_profile_file(path)


def find_profile(port_name: str, profiles: list[MidiProfile] | None = None) -> MidiProfile | None:
    """The profile for a port name: the one with the longest ``match`` substring in it, None when none fits."""
    best: MidiProfile | None = None
    best_len = 0
    for profile in load_profiles() if profiles is None else profiles:
        n = profile.matches(port_name)
        if n > best_len:
            best, best_len = profile, n
    return best
