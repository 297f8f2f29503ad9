"""The mapping layer: declarative TOML files that turn control values into PCA coefficients.

A mapping file is data, never code. It is versioned, validated when it is loaded (each error names the file, the
key, the line and a fix) and loaded into frozen dataclasses. This module is the schema alone; the
run-time transform the frame loop calls is :class:`puppet.live.evaluator.MappingState`.

Example::

    version = 1
    name = "faders on the default face"

    [poses]
    smile = { pc3 = -1.5, pc5 = 0.8 }

    [[map]]
    control = "fader1"        # the control name a device emits
    target = "pc1"            # a component, "pose:NAME", or targets = ["pc2", "pc1"] with controls = [x, y]
    input = [0.0, 1.0]        # the control's range
    output = [-3.0, 3.0]      # in sigma (for a pose: its weight)
    curve = "expo"            # linear, expo, s-curve, or points = [[0, 0], [0.5, 0.2], [1, 1]]
    smoothing = { min_cutoff = 1.0, beta = 0.1 }   # One Euro filter
    takeover = "pickup"       # soft takeover: wait until the fader crosses the current value
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from puppet.errors import FacepuppetError, read_user_text
from puppet.resources import shipped_names

MAPPING_VERSION = 1
CURVES = ("linear", "expo", "s-curve", "points")
COMBINES = ("add", "max", "priority")
TAKEOVERS = ("jump", "pickup")
BUTTON_MODES = ("momentary", "toggle")
ENTRY_KEYS = {
    "control", "controls", "device", "target", "targets", "input", "output", "curve", "expo", "points", "invert",
    "deadzone", "smoothing", "takeover", "button", "attack", "release", "priority", "step", "circle",
}  # fmt: skip
TOP_KEYS = {"version", "name", "description", "combine", "poses", "map", "device", "model"}
COMPONENT = re.compile(r"^pc([1-9][0-9]*)$")


class MappingError(FacepuppetError, ValueError):
    """A mapping file is wrong; the message names the file, the line, the key and how to fix it."""

    def __init__(self, path: str | None, key: str, message: str, fix: str, line: int | None = None) -> None:
        self.path, self.key = path, key
        super().__init__(f"{key}: {message}", file=path or "<mapping>", line=line, fix=fix)


@dataclass(frozen=True)
class OneEuro:
    """One Euro filter settings (Casiez et al. 2012): ``min_cutoff`` Hz at rest, more by ``beta`` per unit
    speed, speed itself smoothed at ``d_cutoff`` Hz."""

    min_cutoff: float = 1.0
    beta: float = 0.0
    d_cutoff: float = 1.0


@dataclass(frozen=True)
class Entry:
    """One control (or an x/y pair of controls) mapped onto one target (or two)."""

    controls: tuple[str, ...]
    targets: tuple[str, ...]
    device: str | None = None
    input: tuple[float, float] = (0.0, 1.0)
    output: tuple[float, float] = (-3.0, 3.0)
    curve: str = "linear"
    expo: float = 2.0
    points: tuple[tuple[float, float], ...] = ()
    invert: bool = False
    deadzone: float = 0.0
    smoothing: OneEuro | None = None
    takeover: str = "jump"
    button: str | None = None
    attack: float = 0.0
    release: float = 0.0
    priority: int = 0
    step: float = 1.0 / 64.0
    circle: bool = False
    line: int | None = None

    @property
    def bipolar(self) -> bool:
        """True when the input range straddles zero (a stick axis): curves and deadzones act about its centre."""
        lo, hi = self.input
        return min(lo, hi) < 0 < max(lo, hi)


@dataclass(frozen=True)
class Mapping:
    """A loaded, validated mapping file."""

    entries: tuple[Entry, ...]
    poses: dict[str, dict[str, float]] = field(default_factory=dict)
    combine: str = "add"
    name: str = ""
    description: str = ""
    source: str | None = None
    device: str | None = None

    def controls(self) -> set[str]:
        """Every control name the mapping listens to."""
        return {c for e in self.entries for c in e.controls}

    def driven_components(self, k: int) -> np.ndarray:
        """(k,) bool: the components this mapping moves (directly or through a pose), for overdubbing."""
        out = np.zeros(k, dtype=bool)
        for e in self.entries:
            for t in e.targets:
                m = COMPONENT.match(t)
                if m and int(m.group(1)) <= k:
                    out[int(m.group(1)) - 1] = True
                elif t.startswith("pose:"):
                    for name in self.poses.get(t[5:], {}):
                        i = int(COMPONENT.match(name).group(1)) - 1
                        if i < k:
                            out[i] = True
        return out


# ---------------------------------------------------------------------------------------------------- loading


def _lines_of(text: str) -> tuple[list[int], list[str]]:
    """Line numbers (1-based) of each ``[[map]]`` header, and the file's lines."""
    lines = text.splitlines()
    heads = [i + 1 for i, line in enumerate(lines) if re.match(r"^\s*\[\[\s*map\s*\]\]", line)]
    return heads, lines


def _key_line(lines: list[str], start: int, end: int, key: str) -> int | None:
    pat = re.compile(rf"^\s*{re.escape(key)}\s*=")
    for n in range(start, min(end, len(lines))):
        if pat.match(lines[n]):
            return n + 1
    return None


def load_mapping(path: str | Path, k: int | None = None) -> Mapping:
    """Read and validate a mapping file (TOML); ``k``, when given, checks component targets against the face."""
    path = Path(path)
    fix = f"give a mapping file (TOML), or a shipped mapping: {', '.join(shipped_names('mapping'))}"
    text = read_user_text(path, "mapping", lambda msg, line: MappingError(str(path), "file", msg, fix, line))
    return parse_mapping(text, str(path), k)


def parse_mapping(text: str, source: str | None = None, k: int | None = None) -> Mapping:
    """Validate mapping TOML text into a :class:`Mapping` (see :func:`load_mapping`)."""
    try:
        doc = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise MappingError(
            source, "syntax", f"not valid TOML ({exc})", "fix the TOML syntax", int(m.group(1)) if m else None
        ) from None
    heads, lines = _lines_of(text)

    def top_line(key: str) -> int | None:
        return _key_line(lines, 0, heads[0] - 1 if heads else len(lines), key)

    def fail(key: str, message: str, fix: str, line: int | None = None) -> MappingError:
        return MappingError(source, key, message, fix, line)

    version = doc.get("version")
    if version is None:
        raise fail("version", "missing", f"add `version = {MAPPING_VERSION}` at the top", 1)
    if not isinstance(version, int) or isinstance(version, bool):
        raise fail(
            "version",
            f"must be an integer, got {version!r}",
            f"write `version = {MAPPING_VERSION}`",
            top_line("version"),
        )
    if version > MAPPING_VERSION:
        raise fail(
            "version", f"version {version} is newer than this facepuppet reads ({MAPPING_VERSION})",
            "upgrade facepuppet, or write the file for version 1", top_line("version"),
        )  # fmt: skip
    for key in doc:
        if key not in TOP_KEYS:
            raise fail(key, "unknown top-level key", f"use one of {', '.join(sorted(TOP_KEYS))}", top_line(key))
    combine = doc.get("combine", "add")
    if combine not in COMBINES:
        raise fail("combine", f"unknown {combine!r}", f"use one of {', '.join(COMBINES)}", top_line("combine"))
    poses: dict[str, dict[str, float]] = {}
    raw_poses = doc.get("poses", {})
    if not isinstance(raw_poses, dict):
        raise fail(
            "poses",
            "must be a table of named poses",
            "write [poses] then `smile = { pc3 = -1.5 }`",
            top_line("poses"),
        )
    pose_line = next((i + 1 for i, s in enumerate(lines) if re.match(r"^\s*\[\s*poses\s*\]", s)), None)
    for name, vec in raw_poses.items():
        line = _key_line(lines, pose_line or 0, len(lines), name) if pose_line else None
        if not isinstance(vec, dict) or not vec:
            raise fail(f"poses.{name}", "must be a table of components", f"write `{name} = {{ pc1 = 1.0 }}`", line)
        clean: dict[str, float] = {}
        for comp, v in vec.items():
            m = COMPONENT.match(comp)
            if not m:
                raise fail(f"poses.{name}.{comp}", "not a component name", "use pc1, pc2, ...", line)
            if k is not None and int(m.group(1)) > k:
                raise fail(f"poses.{name}.{comp}", f"the face has only {k} components", f"use pc1..pc{k}", line)
            if not _is_number(v):
                raise fail(f"poses.{name}.{comp}", f"must be a number (sigma), got {v!r}", "write e.g. 1.5", line)
            clean[comp] = float(v)
        poses[name] = clean
    raw_entries = doc.get("map", [])
    if not isinstance(raw_entries, list) or not raw_entries:
        raise fail("map", "no entries", "add at least one [[map]] table with a control and a target", None)
    entries = []
    for i, raw in enumerate(raw_entries):
        if not isinstance(raw, dict):
            raise fail(
                f"map[{i}]", f"must be a table, got {raw!r:.40}", "write [[map]] tables with control and target"
            )
        start = heads[i] if i < len(heads) else 0
        end = heads[i + 1] - 1 if i + 1 < len(heads) else len(lines)
        entries.append(_entry(raw, i, start, end, lines, poses, k, fail))
    device = doc.get("device")
    return Mapping(
        tuple(entries), poses, combine, str(doc.get("name", "")), str(doc.get("description", "")), source,
        str(device) if device else None,
    )  # fmt: skip


MAX_RANGE = 1e6
"""The largest magnitude a mapping's input or output range may reach: beyond it the arithmetic of a frame (the
span, a curve) overflows to infinity or NaN; no controller or face needs more."""


def _is_number(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(float(v))


def _pair(v: object) -> bool:
    return isinstance(v, list) and len(v) == 2 and all(_is_number(x) for x in v)


def _entry(raw: dict, i: int, start: int, end: int, lines: list[str], poses: dict, k: int | None, fail) -> Entry:
    def line(key: str) -> int | None:
        return _key_line(lines, start, end, key) or start or None

    def err(key: str, message: str, fix: str) -> MappingError:
        return fail(f"map[{i}].{key}", message, fix, line(key))

    for key in raw:
        if key not in ENTRY_KEYS:
            raise err(key, "unknown key", f"use one of {', '.join(sorted(ENTRY_KEYS))}")
    if "control" in raw and "controls" in raw:
        raise err("controls", "both control and controls given", "use control for one, controls = [x, y] for two")
    if "control" in raw:
        if not isinstance(raw["control"], str) or not raw["control"]:
            raise err("control", "must be a control name", 'write e.g. control = "fader1"')
        controls = (raw["control"],)
    elif "controls" in raw:
        c = raw["controls"]
        if not (isinstance(c, list) and len(c) == 2 and all(isinstance(x, str) and x for x in c)):
            raise err("controls", "must be two control names", 'write controls = ["axis0", "axis1"]')
        controls = tuple(c)
    else:
        raise err(
            "control", "missing", 'name the control, e.g. control = "fader1" (facepuppet monitor shows names)'
        )
    if "target" in raw and "targets" in raw:
        raise err("targets", "both target and targets given", "use target for one control, targets for two")
    tkey = "targets" if "targets" in raw else "target"
    t = raw.get(tkey)
    if t is None:
        raise err("target", "missing", 'say what the control moves, e.g. target = "pc1" or "pose:smile"')
    targets = tuple(t) if isinstance(t, list) else (t,)
    if len(targets) != len(controls) or not all(isinstance(x, str) for x in targets):
        raise err(
            tkey, f"{len(controls)} control(s) need {len(controls)} target(s)", "give one target per control"
        )
    for tg in targets:
        m = COMPONENT.match(tg)
        if m:
            if k is not None and int(m.group(1)) > k:
                raise err(tkey, f"{tg}: the face has only {k} components", f"use pc1..pc{k}")
        elif tg.startswith("pose:"):
            if tg[5:] not in poses:
                known = ", ".join(poses) or "none defined"
                raise err(
                    tkey, f"unknown pose {tg[5:]!r} (poses: {known})", "define it under [poses] or fix the name"
                )
        else:
            raise err(tkey, f"unknown target {tg!r}", 'use a component ("pc1") or a pose ("pose:smile")')
    kw: dict = {"controls": controls, "targets": targets, "line": start or None}
    if "device" in raw:
        if not isinstance(raw["device"], str):
            raise err("device", "must be a device name or kind", 'write e.g. device = "midi"')
        kw["device"] = raw["device"]
    for key in ("input", "output"):
        if key in raw:
            if not _pair(raw[key]):
                raise err(key, f"must be two numbers, got {raw[key]!r}", f"write e.g. {key} = [0.0, 1.0]")
            lo, hi = (float(x) for x in raw[key])
            if key == "input" and lo == hi:
                raise err(key, "the range is empty", "give two different ends")
            if not math.isfinite(hi - lo) or max(abs(lo), abs(hi)) > MAX_RANGE:
                what, eg = ("sigmas", "[-3.0, 3.0]") if key == "output" else ("values", "[0.0, 1.0]")
                raise err(
                    key, f"the range {raw[key]!r} is not a usable range of {what}",
                    f"keep both ends within +-{MAX_RANGE:g}, e.g. {key} = {eg}",
                )  # fmt: skip
            kw[key] = (lo, hi)
    is_pose = all(tg.startswith("pose:") for tg in targets)
    if is_pose and "output" not in raw:
        kw["output"] = (0.0, 1.0)
    curve = raw.get("curve", "points" if "points" in raw else "linear")
    if curve not in CURVES:
        raise err("curve", f"unknown curve {curve!r}", f"use one of {', '.join(CURVES)}")
    kw["curve"] = curve
    if "expo" in raw:
        if not _is_number(raw["expo"]) or raw["expo"] <= 0:
            raise err("expo", f"must be a positive number, got {raw['expo']!r}", "write e.g. expo = 2.0")
        kw["expo"] = float(raw["expo"])
    if curve == "points":
        pts = raw.get("points")
        if not (isinstance(pts, list) and len(pts) >= 2 and all(_pair(p) for p in pts)):
            raise err("points", "needs at least two [x, y] pairs", "write points = [[0, 0], [0.5, 0.2], [1, 1]]")
        xs = [float(p[0]) for p in pts]
        if any(b <= a for a, b in zip(xs, xs[1:], strict=False)) or xs[0] < 0 or xs[-1] > 1:
            raise err("points", "x must rise strictly within 0..1", "sort the points by x, from 0 to 1")
        kw["points"] = tuple((float(p[0]), float(p[1])) for p in pts)
    for key in ("invert", "circle"):
        if key in raw:
            if not isinstance(raw[key], bool):
                raise err(key, f"must be true or false, got {raw[key]!r}", f"write {key} = true")
            kw[key] = raw[key]
    if "deadzone" in raw:
        dz = raw["deadzone"]
        if not _is_number(dz) or not 0 <= dz < 1:
            raise err("deadzone", f"must be a fraction in [0, 1), got {dz!r}", "write e.g. deadzone = 0.05")
        kw["deadzone"] = float(dz)
    if "smoothing" in raw:
        s = raw["smoothing"]
        if not isinstance(s, dict) or set(s) - {"min_cutoff", "beta", "d_cutoff"}:
            raise err(
                "smoothing",
                "must be a table of min_cutoff, beta, d_cutoff",
                "write smoothing = { min_cutoff = 1.0, beta = 0.1 }",
            )
        for key, v in s.items():
            if not _is_number(v) or v < 0 or (key != "beta" and v == 0):
                raise err(
                    f"smoothing.{key}", f"must be a positive number, got {v!r}", "cutoffs are in Hz, e.g. 1.0"
                )
        kw["smoothing"] = OneEuro(**{key: float(v) for key, v in s.items()})
    if "takeover" in raw:
        if raw["takeover"] not in TAKEOVERS:
            raise err("takeover", f"unknown {raw['takeover']!r}", f"use one of {', '.join(TAKEOVERS)}")
        kw["takeover"] = raw["takeover"]
    if "button" in raw:
        if raw["button"] not in BUTTON_MODES:
            raise err("button", f"unknown {raw['button']!r}", f"use one of {', '.join(BUTTON_MODES)}")
        if len(controls) != 1:
            raise err("button", "a button maps one control", "use control = ..., not controls")
        kw["button"] = raw["button"]
    for key in ("attack", "release"):
        if key in raw:
            if not _is_number(raw[key]) or raw[key] < 0:
                raise err(key, f"must be seconds >= 0, got {raw[key]!r}", f"write e.g. {key} = 0.1")
            if "button" not in raw:
                raise err(key, "only buttons have attack and release", 'add button = "momentary" or "toggle"')
            kw[key] = float(raw[key])
    if "priority" in raw:
        if not isinstance(raw["priority"], int) or isinstance(raw["priority"], bool):
            raise err("priority", f"must be an integer, got {raw['priority']!r}", "write e.g. priority = 1")
        kw["priority"] = raw["priority"]
    if "step" in raw:
        if not _is_number(raw["step"]) or raw["step"] <= 0:
            raise err(
                "step",
                f"must be a positive number, got {raw['step']!r}",
                "input units per encoder step, e.g. 0.02",
            )
        kw["step"] = float(raw["step"])
    return Entry(**kw)
