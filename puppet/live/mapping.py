"""The mapping layer: declarative TOML files that turn control values into PCA coefficients.

A mapping file is data, never code. It is versioned, validated when it is loaded (each error names the file, the
key, the line and a fix) and loaded into frozen dataclasses. :meth:`Mapping.compile` turns it into a
:class:`MappingState`, the pure transform the frame loop calls: feed it events, then ``evaluate(dt)`` gives the
coefficients for the frame. The per-frame work is vectorised over the mapped channels with numpy.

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

from puppet.errors import FacepuppetError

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

    def compile(self, k: int, poses: dict[str, np.ndarray] | None = None) -> MappingState:
        """The evaluator for a face with ``k`` components (``poses`` adds the face's own named poses)."""
        return MappingState(self, k, poses)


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
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MappingError(
            str(path), "file", "no such mapping file", "check the path (mappings/ has examples)"
        ) from None
    return parse_mapping(text, str(path), k)


def parse_mapping(text: str, source: str | None = None, k: int | None = None) -> Mapping:
    """Validate mapping TOML text into a :class:`Mapping` (see :func:`load_mapping`)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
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
        start = heads[i] if i < len(heads) else 0
        end = heads[i + 1] - 1 if i + 1 < len(heads) else len(lines)
        entries.append(_entry(raw, i, start, end, lines, poses, k, fail))
    device = doc.get("device")
    return Mapping(
        tuple(entries), poses, combine, str(doc.get("name", "")), str(doc.get("description", "")), source,
        str(device) if device else None,
    )  # fmt: skip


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


# ------------------------------------------------------------------------------------------------- evaluation

_LINEAR, _EXPO, _SCURVE, _POINTS = range(4)


class MappingState:
    """A compiled mapping with its running state: the pure per-frame transform from control values to
    coefficients. :meth:`feed` takes events, :meth:`evaluate` advances one frame of ``dt`` seconds.

    Every mapped control is one channel (an x/y entry is two); the frame's work is a handful of numpy operations
    over all channels, so its cost hardly grows with the number of controls.
    """

    def __init__(self, mapping: Mapping, k: int, poses: dict[str, np.ndarray] | None = None) -> None:
        self.mapping = mapping
        self.k = k
        chans: list[tuple[Entry, int]] = [(e, j) for e in mapping.entries for j in range(len(e.controls))]
        n = len(chans)
        self.n = n
        self._routes: dict[tuple[str, str], list[int]] = {}
        self._plain: dict[tuple[str, str], object] = {}
        self._by_control: dict[str, list[tuple[str | None, int]]] = {}  # control -> (device filter, channel)
        for c, (e, j) in enumerate(chans):
            self._by_control.setdefault(e.controls[j], []).append((e.device, c))
        f = np.float64
        self.in_lo = np.array([e.input[0] for e, _ in chans], f)
        self.in_hi = np.array([e.input[1] for e, _ in chans], f)
        self.out_lo = np.array([e.output[0] for e, _ in chans], f)
        self.out_hi = np.array([e.output[1] for e, _ in chans], f)
        self.bipolar = np.array([e.bipolar for e, _ in chans], bool)
        self.invert = np.array([e.invert for e, _ in chans], bool)
        self.deadzone = np.array([e.deadzone for e, _ in chans], f)
        self.curve = np.array([CURVES.index(e.curve) for e, _ in chans], np.int8)
        self.expo = np.array([e.expo for e, _ in chans], f)
        self.points = {c: np.array(e.points, f).T for c, (e, _) in enumerate(chans) if e.curve == "points"}
        self.is_button = np.array([e.button is not None for e, _ in chans], bool)
        self.toggle = np.array([e.button == "toggle" for e, _ in chans], bool)
        self.attack = np.array([e.attack for e, _ in chans], f)
        self.release = np.array([e.release for e, _ in chans], f)
        self.step = np.array([e.step for e, _ in chans], f)
        self.pickup = np.array([e.takeover == "pickup" for e, _ in chans], bool)
        self.priority = np.array([e.priority for e, _ in chans], f)
        self.has_filter = np.array([e.smoothing is not None for e, _ in chans], bool)
        sm = [e.smoothing or OneEuro() for e, _ in chans]
        self.min_cutoff = np.array([s.min_cutoff for s in sm], f)
        self.beta = np.array([s.beta for s in sm], f)
        self.d_cutoff = np.array([s.d_cutoff for s in sm], f)
        # pairs of channels of a circle-limited x/y entry
        pair = [-1] * n
        for c, (e, j) in enumerate(chans):
            if e.circle and len(e.controls) == 2:
                pair[c] = c + 1 if j == 0 else c - 1
        self.pair = np.array(pair, np.int64)
        # targets: a column of the (n, k) contribution matrix per channel
        pose_vecs = dict(poses or {})
        for name, comps in mapping.poses.items():
            v = np.zeros(k)
            for comp, val in comps.items():
                i = int(COMPONENT.match(comp).group(1)) - 1
                if i < k:
                    v[i] = val
            pose_vecs[name] = v
        self.weights = np.zeros((n, k))
        for c, (e, j) in enumerate(chans):
            tg = e.targets[j]
            m = COMPONENT.match(tg)
            if m:
                i = int(m.group(1)) - 1
                if i < k:
                    self.weights[c, i] = 1.0
            else:
                self.weights[c] = pose_vecs.get(tg[5:], np.zeros(k))
        self.combine = mapping.combine
        self.reset()

    def reset(self, current: np.ndarray | None = None) -> None:
        """Forget every control's value; with ``current`` (k,), pick-up faders wait to cross those values."""
        n = self.n
        self.raw = np.full(n, np.nan)  # last input value per channel (NaN: not seen yet)
        self.pressed = np.zeros(n, bool)
        self.latched = np.zeros(n, bool)
        self.level = np.zeros(n)  # button envelopes 0..1
        self.x_prev = np.full(n, np.nan)
        self.dx_prev = np.zeros(n)
        self.picked = ~self.pickup
        self.held = np.zeros(n)  # what a pick-up channel holds until picked
        self.last_side = np.zeros(n)
        self.touched = np.zeros(n)  # frame counter of the last input, for priority
        self.frame = 0
        self._observed = None
        if current is not None:
            for c in range(n):
                w = self.weights[c]
                j = int(np.argmax(np.abs(w)))
                if w[j] != 0:
                    self.held[c] = current[j] / w[j]

    # ---------------------------------------------------------------- events
    def channels(self, device: str, control: str) -> list[int]:
        """The channels an event from ``device`` for ``control`` drives (entries may filter by device)."""
        key = (device, control)
        hit = self._routes.get(key)
        if hit is None:
            hit = [
                c for dev, c in self._by_control.get(control, ()) if dev is None or dev == device or dev in device
            ]
            self._routes[key] = hit
        return hit

    def _route(self, key: tuple[str, str]):
        """How a control reaches the channels: one plain channel (an int, the common case), none (-1), or a
        (plain channels, button channels) pair."""
        chans = self.channels(*key)
        cont = [c for c in chans if not self.is_button[c]]
        buttons = [c for c in chans if self.is_button[c]]
        if not buttons and len(cont) == 1:
            return cont[0]
        if not chans:
            return -1
        return (cont, buttons)

    def feed_latest(self, latest: dict[tuple[str, str], float]) -> None:
        """Apply the latest value of each continuous control at once (what a frame does with its events)."""
        plain = self._plain
        try:
            routes = [plain[key] for key in latest]
        except KeyError:
            for key in latest:
                if key not in plain:
                    plain[key] = self._route(key)
            routes = [plain[key] for key in latest]
        values = list(latest.values())
        idx = [r for r in routes if type(r) is int and r >= 0]
        if len(idx) == len(routes):
            vals = values
        else:
            vals = [v for r, v in zip(routes, values, strict=True) if type(r) is int and r >= 0]
            for key, r, v in zip(latest, routes, values, strict=True):
                if type(r) is tuple:
                    cont, buttons = r
                    idx.extend(cont)
                    vals.extend([v] * len(cont))
                    if buttons:
                        self.feed(key[0], key[1], v)
        if idx:
            self.raw[idx] = vals
            self.touched[idx] = self.frame + 1

    def feed(self, device: str, control: str, value: float, kind: str = "continuous") -> None:
        """Apply one control event: the latest value for a continuous control, a step for a relative encoder,
        an edge for a button (a toggle flips on each press)."""
        for c in self.channels(device, control):
            self.touched[c] = self.frame + 1
            if self.is_button[c]:
                down = value >= 0.5
                if down and not self.pressed[c] and self.toggle[c]:
                    self.latched[c] = not self.latched[c]
                self.pressed[c] = down
            elif kind == "relative":
                base = self.raw[c] if not np.isnan(self.raw[c]) else (self.in_lo[c] + self.in_hi[c]) / 2
                span = self.in_hi[c] - self.in_lo[c]
                lo, hi = min(self.in_lo[c], self.in_hi[c]), max(self.in_lo[c], self.in_hi[c])
                self.raw[c] = float(np.clip(base + value * self.step[c] * span, lo, hi))
            else:
                self.raw[c] = value

    # ---------------------------------------------------------------- one frame
    def _plan(self) -> None:
        """Decide once which stages any channel needs, so a frame runs only those."""
        self._scale = 1.0 / (self.in_hi - self.in_lo)
        self._mid = (self.out_lo + self.out_hi) / 2.0
        self._half = (self.out_hi - self.out_lo) / 2.0
        self._span = self.out_hi - self.out_lo
        self._any_bipolar = bool(self.bipolar.any())
        self._any_invert = bool(self.invert.any())
        self._any_dz = bool((self.deadzone > 0).any())
        self._dz_gain = 1.0 / (1.0 - self.deadzone)
        self._expo_idx = np.flatnonzero(self.curve == _EXPO)
        self._scurve_idx = np.flatnonzero(self.curve == _SCURVE)
        self._any_button = bool(self.is_button.any())
        self._any_filter = bool(self.has_filter.any())
        self._any_pair = bool((self.pair >= 0).any())
        self._nonzero = self.weights != 0

    def evaluate(self, dt: float) -> np.ndarray:
        """Advance one frame of ``dt`` seconds and return the (k,) coefficients the mapping asks for."""
        if not hasattr(self, "_scale"):
            self._plan()
        self.frame += 1
        raw = self.raw
        seen = raw == raw  # not NaN
        all_seen = bool(seen.all())
        u = ((raw if all_seen else np.where(seen, raw, self.in_lo)) - self.in_lo) * self._scale
        np.maximum(u, 0.0, out=u)
        np.minimum(u, 1.0, out=u)
        # position about the rest point: the centre for a bipolar input, the low end otherwise
        s = np.where(self.bipolar, 2.0 * u - 1.0, u) if self._any_bipolar else u
        if self._any_invert:
            s = np.where(self.invert, np.where(self.bipolar, -s, 1.0 - s), s)
        if self._any_bipolar:
            sign = np.sign(s)
            mag = np.abs(s)
        else:
            sign, mag = 1.0, s
        if self._any_dz:
            mag = np.maximum(mag - self.deadzone, 0.0) * self._dz_gain
        shaped = mag if not (len(self._expo_idx) or len(self._scurve_idx) or self.points) else mag.copy()
        if len(self._expo_idx):
            i = self._expo_idx
            shaped[i] = mag[i] ** self.expo[i]
        if len(self._scurve_idx):
            i = self._scurve_idx
            p, q = mag[i] ** self.expo[i], (1.0 - mag[i]) ** self.expo[i]
            shaped[i] = p / np.maximum(p + q, 1e-300)
        for c, (xs, ys) in self.points.items():
            shaped[c] = np.interp(mag[c], xs, ys)
        if self._any_bipolar:
            signed = sign * shaped
            out = np.where(self.bipolar, self._mid + signed * self._half, self.out_lo + shaped * self._span)
        else:
            signed = shaped
            out = self.out_lo + shaped * self._span
        # x/y pairs limited to the unit circle
        if self._any_pair:
            has = self.pair >= 0
            r = np.sqrt(signed**2 + np.where(has, signed[np.maximum(self.pair, 0)], 0.0) ** 2)
            scale = np.where(has & (r > 1.0), 1.0 / np.maximum(r, 1e-300), 1.0)
            out = np.where(has & self.bipolar, self._mid + signed * scale * self._half, out)
        # buttons: a target level (pressed or latched) approached at the attack and release rates
        if self._any_button:
            on = np.where(self.toggle, self.latched, self.pressed)
            rate_up = np.where(self.attack > 0, dt / np.maximum(self.attack, 1e-12), np.inf)
            rate_dn = np.where(self.release > 0, dt / np.maximum(self.release, 1e-12), np.inf)
            level = np.where(on, np.minimum(self.level + rate_up, 1.0), np.maximum(self.level - rate_dn, 0.0))
            self.level = np.where(self.is_button, level, self.level)
            out = np.where(self.is_button, self.out_lo + self.level * self._span, out)
            observed = seen | (self.is_button & (self.level > 0))
            seen = seen | self.is_button
        else:
            observed = seen
        # One Euro smoothing, at the frame rate
        if self._any_filter:
            if getattr(self, "_dt", None) != dt:  # the smoothing factors that depend on dt alone
                self._dt, self._tdt = dt, 2.0 * np.pi * dt
                self._a_d = 1.0 / (1.0 + 1.0 / (self._tdt * self.d_cutoff))
            x_prev = np.where(self.x_prev == self.x_prev, self.x_prev, out)
            step = out - x_prev
            edx = self.dx_prev + self._a_d * (step * (1.0 / dt) - self.dx_prev)
            tc = self._tdt * (self.min_cutoff + self.beta * np.abs(edx))
            filt = x_prev + (tc / (tc + 1.0)) * step
            upd = self.has_filter & seen
            if upd.all():  # every channel smoothed and seen: no masking needed
                self.x_prev, self.dx_prev, out = filt, edx, filt
            else:
                self.x_prev = np.where(upd, filt, self.x_prev)
                self.dx_prev = np.where(upd, edx, self.dx_prev)
                out = np.where(upd, filt, out)
        # soft takeover: a pick-up fader holds the current value until it crosses it
        if not self.picked.all():
            side = np.sign(out - self.held)
            crossed = seen & ((side == 0) | ((self.last_side != 0) & (side != self.last_side)))
            self.picked = self.picked | crossed
            self.last_side = np.where(seen, side, self.last_side)
            out = np.where(self.picked, out, self.held)
            seen = seen | ~self.picked
        contrib = out if all_seen else np.where(seen, out, 0.0)
        self._observed = observed
        return self._combine(contrib, seen)

    @property
    def active(self) -> np.ndarray:
        """(k,) bool: the components that some channel with a value (or a sounding button) moves."""
        observed = getattr(self, "_observed", None)
        if observed is None:
            return np.zeros(self.k, bool)
        return (self._nonzero & observed[:, None]).any(axis=0)

    def _combine(self, contrib: np.ndarray, active: np.ndarray) -> np.ndarray:
        if self.combine == "add":
            return contrib @ self.weights
        per = contrib[:, None] * self.weights  # (n, k)
        if self.combine == "max":
            idx = np.argmax(np.abs(per), axis=0)
            return per[idx, np.arange(self.k)]
        # priority: the highest-priority active channel moving a component wins; ties go to the latest touched
        rank = np.where(active, self.priority * 1e9 + self.touched, -np.inf)
        score = np.where(self.weights != 0, rank[:, None], -np.inf)
        idx = np.argmax(score, axis=0)
        has = np.isfinite(score[idx, np.arange(self.k)])
        return np.where(has, per[idx, np.arange(self.k)], 0.0)
