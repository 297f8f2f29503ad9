"""Simulated devices: controls scripted in TOML (``sim://script.toml``) and the keyboard as a fader box.

A script gives each control a waveform over time (sine, triangle, square, saw, ramp, steps, smoothed noise, a
constant), so a performance can be made, tested and recorded with no hardware. A script's values are a pure
function of time since the device opened (:meth:`Script.sample`); the device only samples it at its rate.
"""

from __future__ import annotations

import math
import threading
import time
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from devices.base import Device, DeviceError, DeviceInfo, DeviceSpec
from devices.events import Clock, ControlEvent, EventQueue
from puppet.errors import read_user_text
from puppet.resources import resolve, shipped_names

SCRIPT_VERSION = 1
WAVES = ("sine", "triangle", "square", "saw", "ramp", "steps", "noise", "constant")
KINDS = ("continuous", "button")


@dataclass(frozen=True)
class Wave:
    """One scripted control: ``value(t) = offset + amplitude * shape(freq * t + phase)`` for the periodic
    waves; a ramp from ``start`` to ``end`` over ``begin``..``finish`` s; ``steps`` holding ``values`` from each
    of ``times``; ``noise`` a seeded random walk smoothed below ``freq`` Hz."""

    name: str
    wave: str = "sine"
    freq: float = 0.5
    amplitude: float = 0.5
    offset: float = 0.5
    phase: float = 0.0
    start: float = 0.0
    end: float = 1.0
    begin: float = 0.0
    finish: float = 1.0
    times: tuple[float, ...] = ()
    values: tuple[float, ...] = ()
    seed: int = 0
    kind: str = "continuous"
    lo: float = 0.0
    hi: float = 1.0
    _noise: np.ndarray | None = field(default=None, compare=False, repr=False)

    def value(self, t: float) -> float:
        """The control's value at ``t`` seconds, clipped to ``lo``..``hi``."""
        w = self.wave
        x = self.freq * t + self.phase
        if w == "sine":
            v = self.offset + self.amplitude * math.sin(2 * math.pi * x)
        elif w == "triangle":
            v = self.offset + self.amplitude * (4 * abs(x - math.floor(x + 0.5)) - 1)
        elif w == "square":
            v = self.offset + self.amplitude * (1.0 if (x - math.floor(x)) < 0.5 else -1.0)
        elif w == "saw":
            v = self.offset + self.amplitude * (2 * (x - math.floor(x)) - 1)
        elif w == "ramp":
            if self.finish <= self.begin:
                v = self.end if t >= self.begin else self.start
            else:
                a = min(max((t - self.begin) / (self.finish - self.begin), 0.0), 1.0)
                v = self.start + a * (self.end - self.start)
        elif w == "steps":
            i = int(np.searchsorted(np.asarray(self.times), t, side="right")) - 1
            v = self.values[i] if i >= 0 else self.offset
        elif w == "noise":
            table = self._noise
            pos = t * 100.0
            i = int(pos) % (len(table) - 1)
            frac = pos - math.floor(pos)
            v = self.offset + self.amplitude * float(table[i] + frac * (table[i + 1] - table[i]))
        else:
            v = self.offset
        return float(min(max(v, self.lo), self.hi))


@dataclass(frozen=True)
class Script:
    """A simulated device: its controls and how often they are sampled."""

    name: str
    controls: tuple[Wave, ...]
    rate: float = 60.0
    duration: float | None = None
    source: str | None = None

    def sample(self, t: float) -> list[tuple[str, float, str]]:
        """Every control's (name, value, kind) at ``t`` seconds (looping over ``duration`` when set)."""
        if self.duration:
            t = t % self.duration
        return [(w.name, w.value(t), w.kind) for w in self.controls]


def _noise_table(seed: int, cutoff: float) -> np.ndarray:
    """10 minutes of a smooth random signal in -1..1 at 100 samples a second (a filtered random walk)."""
    from scipy.signal import lfilter

    rng = np.random.default_rng(seed)
    white = rng.standard_normal(60_000)
    a = 1.0 - math.exp(-2 * math.pi * max(cutoff, 1e-3) / 100.0)
    out = lfilter([a], [1.0, a - 1.0], lfilter([a], [1.0, a - 1.0], white))  # two poles: smooth, not jagged
    return out / max(np.abs(out).max(), 1e-12)


def _finite(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def load_script(path: str | Path) -> Script:
    """Read and validate a simulation script; errors name the file, the key and a fix."""
    path = Path(path)
    known = ", ".join(shipped_names("script"))
    missing = f"no such simulation script; give a path or a shipped one ({known})"
    text = read_user_text(path, "simulation script", missing=missing, kind=DeviceError)
    try:
        doc = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        why = " ".join(str(exc).split()) or "nested too deeply"
        raise DeviceError(f"{path}: not valid TOML: {why}") from None

    def bad(key: str, msg: str, fix: str) -> DeviceError:
        return DeviceError(f"{path}: {key}: {msg}; {fix}")

    if doc.get("version") != SCRIPT_VERSION:
        raise bad(
            "version",
            f"expected {SCRIPT_VERSION}, got {doc.get('version')!r}",
            f"write version = {SCRIPT_VERSION}",
        )
    raw = doc.get("control", [])
    if not isinstance(raw, list) or not raw:
        raise bad("control", "no controls", 'add [[control]] tables with name = "fader1" and a wave')
    waves = []
    numbers = ("freq", "amplitude", "offset", "phase", "start", "end", "begin", "finish", "lo", "hi")
    for i, c in enumerate(raw):
        if not isinstance(c, dict):
            raise bad(f"control[{i}]", f"must be a table, got {c!r:.40}", "write [[control]] tables")
        if not isinstance(c.get("name"), str) or not c["name"]:
            raise bad(f"control[{i}].name", "missing", 'name the control, e.g. name = "fader1"')
        wave = c.get("wave", "sine")
        if wave not in WAVES:
            raise bad(f"control[{i}].wave", f"unknown {wave!r}", f"use one of {', '.join(WAVES)}")
        kw = {"name": c["name"], "wave": wave}
        for key in numbers:
            if key in c:
                if not _finite(c[key]):
                    raise bad(
                        f"control[{i}].{key}", f"must be a number, got {c[key]!r}", f"write e.g. {key} = 0.5"
                    )
                kw[key] = float(c[key])
        kind = c.get("kind", "continuous")
        if kind not in KINDS:
            raise bad(f"control[{i}].kind", f"unknown {kind!r}", f"use one of {', '.join(KINDS)}")
        kw["kind"] = kind
        if wave == "steps":
            times, values = c.get("times"), c.get("values")
            if not (
                isinstance(times, list)
                and isinstance(values, list)
                and len(times) == len(values)
                and times
                and all(_finite(x) for x in times + values)
            ):
                raise bad(
                    f"control[{i}].times",
                    "steps need times and values of the same length",
                    "write times = [0, 1], values = [0, 1]",
                )
            kw["times"], kw["values"] = tuple(float(x) for x in times), tuple(float(x) for x in values)
        extra = set(c) - set(numbers) - {"name", "wave", "kind", "times", "values", "seed"}
        if extra:
            raise bad(f"control[{i}].{sorted(extra)[0]}", "unknown key", "see mappings/sim_demo.toml for the keys")
        if wave == "noise":
            seed = c.get("seed", i)
            if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2**63:
                raise bad(
                    f"control[{i}].seed", f"must be a whole number >= 0, got {seed!r}", "write e.g. seed = 1"
                )
            kw["seed"] = seed
            kw["_noise"] = _noise_table(kw["seed"], kw.get("freq", 0.5))
        waves.append(Wave(**kw))
    rate = doc.get("rate", 60.0)
    if not _finite(rate) or not 1 <= rate <= 1000:
        raise bad("rate", f"must be 1..1000 samples a second, got {rate!r}", "write rate = 60")
    duration = doc.get("duration")
    if duration is not None and not (_finite(duration) and duration >= 0):
        raise bad("duration", f"must be seconds >= 0, got {duration!r}", "write e.g. duration = 10")
    name = doc.get("name", path.stem)
    if not isinstance(name, str):
        raise bad("name", f"must be a text, got {name!r:.40}", 'write e.g. name = "my faders"')
    return Script(
        str(doc.get("name", path.stem)),
        tuple(waves),
        float(rate),
        float(duration) if duration else None,
        str(path),
    )


class SimDevice(Device):
    """Plays a :class:`Script`: every 1/rate seconds, each control's value at the time since opening."""

    scheme = "sim"

    def __init__(self, spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic) -> None:
        super().__init__(spec, events, clock, name=f"sim:{Path(spec.target).stem}")
        self.script = load_script(resolve("script", spec.target))
        self._t0 = 0.0
        self._n = 0
        self._wake = threading.Event()

    def _connect(self) -> None:
        self._t0 = self.clock()
        self._n = 0

    def _read(self) -> Iterable[ControlEvent]:
        period = 1.0 / self.script.rate
        due = self._t0 + self._n * period
        wait = due - self.clock()
        if wait > 0:
            self._wake.wait(wait)
        if self.closed:
            return []
        self._n += 1
        t = self.clock()
        return [ControlEvent(self.name, n, v, t, k) for n, v, k in self.script.sample(due - self._t0)]

    def _disconnect(self) -> None:
        pass

    def _interrupt(self) -> None:
        self._wake.set()


KEY_FADERS = 8
KEY_SPEED = 0.8  # fader travel per second while a key is held


class KeyboardDevice(Device):
    """The keyboard as a fader box: holding 1..8 raises fader1..fader8, Shift with it lowers it.

    The window calls :meth:`key` from its own thread on each key press and release; this device's thread
    integrates held keys at 60 Hz and emits the faders that moved.
    """

    scheme = "keyboard"

    def __init__(self, spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic) -> None:
        super().__init__(spec, events, clock, name="keyboard")
        self.values = np.full(KEY_FADERS, 0.5)
        self._dir = np.zeros(KEY_FADERS)
        self._wake = threading.Event()
        self._last = 0.0

    def key(self, index: int, direction: int) -> None:
        """Fader ``index`` (0-based) starts moving up (+1), down (-1) or stops (0)."""
        if 0 <= index < KEY_FADERS:
            with self._lock:
                self._dir[index] = direction
            self._wake.set()

    def _connect(self) -> None:
        self._last = self.clock()

    def _read(self) -> Iterable[ControlEvent]:
        with self._lock:
            moving = self._dir.any()
        if not moving:
            self._wake.wait(0.25)
            self._wake.clear()
            self._last = self.clock()
            return []
        time.sleep(1 / 60)
        now = self.clock()
        dt, self._last = now - self._last, now
        with self._lock:
            d = self._dir.copy()
        old = self.values.copy()
        self.values = np.clip(self.values + d * KEY_SPEED * dt, 0.0, 1.0)
        return [
            ControlEvent(self.name, f"fader{i + 1}", float(self.values[i]), now)
            for i in np.flatnonzero(self.values != old)
        ]

    def _disconnect(self) -> None:
        pass

    def _interrupt(self) -> None:
        self._wake.set()


def open_device(spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic) -> Device:
    """A simulated device for ``sim://SCRIPT.toml`` or ``keyboard://``."""
    if spec.scheme == "keyboard":
        return KeyboardDevice(spec, events, clock)
    return SimDevice(spec, events, clock)


def enumerate_devices() -> list[DeviceInfo]:
    """The keyboard fader box is always there; scripts are files, so they are not listed."""
    return [DeviceInfo("keyboard", "keyboard://", "the keyboard as a fader box: hold 1-8 (Shift: down)")]
