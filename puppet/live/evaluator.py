"""The mapping at run time: the pure per-frame transform from control values to coefficients.

:mod:`puppet.live.mapping` is the file format (validated, frozen); this module is what runs every frame: curves,
deadzones, soft takeover, One Euro smoothing, buttons with attack and release, relative encoders, combining.

A frame costs what its calls cost: a numpy call is about a microsecond whatever its length, a Python float
operation some tens of nanoseconds. So a mapping is compiled, and how is chosen by the mapping alone (never by
timing, so a replay is the same on every machine): up to :data:`SCALAR_MAX_CHANNELS` channels into
straight-line Python over plain floats, generated for that mapping with its constants written in and the stages
it does not use left out; above that the same generated code runs until the state is steady, and then, for a
mapping of plain channels, a numpy plan over runs of like channels, one call a stage whatever the number of
controls ("hybrid"). The numpy path can also run on its own, every stage masked ("numpy"). All compute the same
transform and agree to rounding.

Where the install built it (:mod:`puppet.live._frame`, a small C module), the steady frame of the scalar path runs
compiled: the same operations on the same doubles in the same order, so the same coefficients bit for bit, at a
small fraction of the cost (some 10-15 ns a channel and 40 ns an event taken). A mapping it takes (buttons,
encoders and x/y circles included; not priority combining) then stays on the scalar path at any size.
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from puppet.face.model import clamp_list
from puppet.live.mapping import COMPONENT, Entry, Mapping, OneEuro

try:  # the steady frame compiled (puppet/live/_frame.c), where the install built it
    from puppet.live import _frame as _native
except ImportError:  # pragma: no cover - a build without a C compiler: the generated Python does it all
    _native = None

NATIVE = _native is not None
"""Whether the compiled steady frame is built here. It computes what the generated scalar Python computes,
operation for operation, so a take is the same bit for bit with it or without it."""

SCALAR_MAX_CHANNELS = 32
"""Without the compiled steady frame (or for a mapping it does not take), mappings of at most this many
channels run as generated scalar Python alone, larger ones hand over to the
numpy plan once steady: measured on a 2-core machine, a steady scalar frame costs about 4 us plus 0.5 us a
channel, the numpy plan about 17 us plus 0.1 us a channel (some twenty calls of 0.7 us), so they cross at 32 to
40 channels; before the state is steady (or for good, for buttons, circles, bipolar inputs, deadzones) the
scalar code stays, since the masked numpy frame costs well over 100 us."""

_INF = math.inf
_F32 = np.float32


def _ufunc_clip():
    """numpy's clip ufunc itself (one call, where ``np.clip`` adds several microseconds of Python), or None."""
    for mod in ("_core", "core"):
        umath = getattr(getattr(np, mod, None), "umath", None)
        if umath is not None and isinstance(getattr(umath, "clip", None), np.ufunc):
            return umath.clip
    return None


_CLIP = _ufunc_clip()


def _finite(v: float) -> bool:
    """True for a finite number (``v - v`` is NaN for NaN and for either infinity)."""
    return v - v == 0.0


@dataclass(frozen=True)
class _Channel:
    """One mapped control of an entry (an x/y entry makes two), with the weights it adds to each component."""

    entry: Entry
    j: int  # which of the entry's controls
    index: int  # position in the mapping's own order (ties in max and priority combining go to the first)
    weights: np.ndarray  # (k,) what a unit contribution adds to each component

    @property
    def control(self) -> str:
        return self.entry.controls[self.j]

    @property
    def curve_key(self) -> tuple:
        """Channels with equal keys shape their values the same way (one numpy call serves them all)."""
        e = self.entry
        if e.curve == "linear":
            return (0, 0.0)
        if e.curve == "expo":
            return (1, e.expo)
        if e.curve == "s-curve":
            return (2, e.expo)
        return (3, float(self.index))  # a points table is the channel's own


def dt_constants(smoothing: OneEuro, dt: float) -> tuple[float, float, float, float, float]:
    """The One Euro filter's factors at period ``dt``: ``(c1, c2, tb, tm, tn)``. Each frame the speed becomes
    ``c1 * step + c2 * speed`` and the value moves ``(tm + v) / (tn + v)`` of its step, ``v = tb * |speed|``,
    that is, it stays ``1 / (tn + v)`` of the step behind the input (``tn = tm + 1``): Casiez et al.'s filter
    with its dt-only factors worked out once."""
    tdt = 2.0 * math.pi * dt
    a_d = 1.0 / (1.0 + 1.0 / (tdt * smoothing.d_cutoff))
    tm = tdt * smoothing.min_cutoff
    return a_d / dt, 1.0 - a_d, tdt * smoothing.beta, tm, tm + 1.0


def _rates(entry: Entry, dt: float) -> tuple[float, float]:
    """A button's level change per frame going up and down (infinite: it jumps)."""
    up = dt / max(entry.attack, 1e-12) if entry.attack > 0 else _INF
    dn = dt / max(entry.release, 1e-12) if entry.release > 0 else _INF
    return up, dn


def _interp(x: float, xs: tuple[float, ...], ys: tuple[float, ...]) -> float:
    """``np.interp(x, xs, ys)`` for one value, operation for operation (the points curve)."""
    if x >= xs[-1]:
        return ys[-1]
    if x < xs[0]:
        return ys[0]
    j = 0
    while xs[j + 1] <= x:
        j += 1
    if xs[j] == x:
        return ys[j]
    return (ys[j + 1] - ys[j]) / (xs[j + 1] - xs[j]) * (x - xs[j]) + ys[j]


@dataclass(frozen=True, eq=False)
class Limits:
    """A face model's valid space as the frame needs it: the per-component limits as floats and as arrays
    (and their negation), the Mahalanobis radius; ``source`` is the model's limits array it was read from."""

    values: list[float]
    arr: np.ndarray
    neg: np.ndarray
    max_norm: float
    source: np.ndarray

    @classmethod
    def of(cls, limits: np.ndarray, max_norm: float) -> Limits:
        """Read ``limits`` (k,) and ``max_norm`` (a model's :attr:`~FaceModel.limits` and ``max_norm``)."""
        arr = np.array(limits, dtype=np.float64)
        return cls(arr.tolist(), arr, -arr, float(max_norm), limits)


def _pairs(chans: list[_Channel]) -> list[int]:
    """Per channel, the other channel of its x/y circle, or -1."""
    pair = [-1] * len(chans)
    where = {(ch.entry, ch.j): c for c, ch in enumerate(chans)}
    for c, ch in enumerate(chans):
        if ch.entry.circle and len(ch.entry.controls) == 2:
            pair[c] = where[(ch.entry, 1 - ch.j)]
    return pair


# ------------------------------------------------------------------------------------------------- the state


class MappingState:
    """A compiled mapping with its running state: the pure per-frame transform from control values to
    coefficients. :meth:`feed` takes events, :meth:`evaluate` advances one frame of ``dt`` seconds.

    Every mapped control is one channel (an x/y entry is two). ``path`` is ``"scalar"``, ``"numpy"``,
    ``"hybrid"`` (scalar until steady, then numpy) or ``"auto"`` (scalar up to :data:`SCALAR_MAX_CHANNELS`
    channels, hybrid above); they give the same values to rounding, and each the same values every time for the
    same events. Non-finite control values are dropped
    (counted in :attr:`nonfinite_in`); a coefficient that comes out non-finite all the same (extreme but finite
    settings can overflow) is replaced by :attr:`fallback` and counted in :attr:`nonfinite_out`, so what leaves
    the mapping is always finite.
    """

    def __init__(
        self,
        mapping: Mapping,
        k: int,
        poses: dict[str, np.ndarray] | None = None,
        path: str = "auto",
        native: bool = True,
    ) -> None:
        if path not in ("auto", "scalar", "numpy", "hybrid"):
            raise ValueError(f"path must be auto, scalar, numpy or hybrid, got {path!r}")
        self.mapping = mapping
        self.k = k
        self.combine = mapping.combine
        pose_vecs = dict(poses or {})
        for name, comps in mapping.poses.items():
            v = np.zeros(k)
            for comp, val in comps.items():
                i = int(COMPONENT.match(comp).group(1)) - 1
                if i < k:
                    v[i] = val
            pose_vecs[name] = v
        chans: list[_Channel] = []
        for e in mapping.entries:
            for j, tg in enumerate(e.targets):
                m = COMPONENT.match(tg)
                if m:
                    w = np.zeros(k)
                    i = int(m.group(1)) - 1
                    if i < k:
                        w[i] = 1.0
                else:
                    w = np.array(pose_vecs.get(tg[5:], np.zeros(k)), dtype=np.float64).reshape(k)
                chans.append(_Channel(e, j, len(chans), w))
        self.n = n = len(chans)
        can_native = native and NATIVE and self.combine != "priority"  # it takes any channels, add or max
        if path == "auto":
            path = "scalar" if n <= SCALAR_MAX_CHANNELS or can_native else "hybrid"
        self.path = path
        self.native = can_native and path == "scalar"
        """Whether the steady frame runs compiled (:mod:`puppet.live._frame`): on the scalar path, for a mapping
        that does not combine by priority, where the install built it."""
        if self.path != "scalar":
            # like channels side by side, so that a stage is one call over a slice: smoothed ones first, buttons
            # after the rest of their part, each part by curve; the mapping's own order is kept within a run
            chans.sort(key=lambda ch: (ch.entry.smoothing is None, ch.entry.button is not None, ch.curve_key))
        self.chans = chans
        self.weights = np.array([ch.weights for ch in chans], dtype=np.float64).reshape(n, k)
        self._moved = (self.weights != 0).any(axis=0)
        self.fallback = np.zeros(k)
        self.nonfinite_in = 0
        self.nonfinite_out = 0
        self.on_replaced: Callable[[int], None] | None = None
        """Called with the number of coefficients replaced, when a frame replaces some."""
        self._by_control: dict[str, list[tuple[str | None, int]]] = {}
        for c, ch in enumerate(chans):
            self._by_control.setdefault(ch.control, []).append((ch.entry.device, c))
        self._device_filters = any(e.device is not None for e in mapping.entries)
        self._routes: dict[tuple[str, str], list[int]] = {}
        self._plain: dict[tuple[str, str], object] = {}
        self._fast: dict[str | None, dict[str, int]] = {}
        self._fast_any = self.fast_routes("")  # the one table when no entry filters by device
        self._fast_ok = not self._device_filters and self.combine != "priority"
        """Whether frames may take the fast way in (one route table by control name, no touch marks)."""
        self.is_button = [ch.entry.button is not None for ch in chans]
        self.toggle = [ch.entry.button == "toggle" for ch in chans]
        self.pair = _pairs(chans)
        self._dt: float | None = None
        impls = {"scalar": _ScalarFrame, "numpy": _NumpyFrame, "hybrid": _HybridFrame}
        self._impl: _ScalarFrame | _NumpyFrame | _HybridFrame = impls[self.path](self)
        self.reset()

    # ---------------------------------------------------------------- state
    def reset(self, current: np.ndarray | None = None) -> None:
        """Forget every control's value; with ``current`` (k,), pick-up faders wait to cross those values."""
        n = self.n
        nan = math.nan
        self.raw: list[float] = [nan] * n + [0.0]  # the last slot takes the values of unmapped controls
        self.pressed = [False] * n
        self.latched = [False] * n
        self.touched = [0] * n  # frame counter of the last input, for priority
        self._frame = [0]
        held = [0.0] * n
        if current is not None:
            for c in range(n):
                w = self.weights[c]
                j = int(np.argmax(np.abs(w)))
                if w[j] != 0:
                    held[c] = float(current[j] / w[j])
        self._write = self._make_writer()
        self.frame_events: Callable | None = None
        """``frame_events(events, limits)``: the fast way in and the clamped frame in one call (``limits`` a
        :class:`Limits`, never None), or None where the fast way in is not taken (see :meth:`_make_writer`):
        the generated steady frame that takes the events itself while the scalar code runs steady, else the
        writer."""
        self._impl.reset(held)
        self._refresh_fused()

    def _refresh_fused(self) -> None:
        """Point :attr:`frame_events` at what takes a frame's events now (the paths call this on a switch)."""
        if not self._fast_ok:
            self.frame_events = None
            return
        fused = self._impl.fused_now()
        self.frame_events = self._write if fused is None else fused

    @property
    def frame(self) -> int:
        """Frames evaluated since the last reset."""
        return self._frame[0]

    @property
    def steady(self) -> bool:
        """True once every channel has had a value and every pick-up fader has been picked up: from then on a
        frame runs without the start-up checks."""
        return self._impl.steady

    @property
    def nonfinite_out(self) -> int:
        """Coefficients the mapping produced non-finite and replaced by :attr:`fallback`."""
        return self._replaced

    @nonfinite_out.setter
    def nonfinite_out(self, value: int) -> None:
        self._replaced = value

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

    def fast_routes(self, device: str) -> dict[str, int]:
        """Control name -> raw slot for ``device``: the controls seen so far that drive one plain channel, or
        none (a spare slot). Controls driving several channels or a button are left out, for the general way."""
        key = device if self._device_filters else None
        table = self._fast.get(key)
        if table is None:
            table = self._fast[key] = {}
        return table

    def feed_latest(self, latest: dict[tuple[str, str], float]) -> None:
        """Apply the latest value of each continuous control at once (what a frame does with its events).
        Non-finite values are dropped and counted in :attr:`nonfinite_in`."""
        plain = self._plain
        raw = self.raw
        touched = self.touched
        mark = self._frame[0] + 1
        for key, v in latest.items():
            if not _finite(v):
                self.nonfinite_in += 1
                continue
            r = plain.get(key)
            if r is None:
                r = plain[key] = self._route(key)
                if type(r) is int and self.combine != "priority":  # priority needs every touch marked
                    self.fast_routes(key[0])[key[1]] = r if r >= 0 else self.n
            if type(r) is int:
                if r >= 0:
                    raw[r] = v
                    touched[r] = mark
                continue
            cont, buttons = r
            for c in cont:
                raw[c] = v
                touched[c] = mark
            if buttons:
                self.feed(key[0], key[1], v)

    def feed(self, device: str, control: str, value: float, kind: str = "continuous") -> None:
        """Apply one control event: the latest value for a continuous control, a step for a relative encoder,
        an edge for a button (a toggle flips on each press). A non-finite value is dropped and counted."""
        if not _finite(value):
            self.nonfinite_in += 1
            return
        raw = self.raw
        mark = self._frame[0] + 1
        for c in self.channels(device, control):
            self.touched[c] = mark
            if self.is_button[c]:
                down = value >= 0.5
                if down and not self.pressed[c] and self.toggle[c]:
                    self.latched[c] = not self.latched[c]
                self.pressed[c] = down
            elif kind == "relative":
                e = self.chans[c].entry
                lo_in, hi_in = e.input
                base = raw[c] if raw[c] == raw[c] else (lo_in + hi_in) / 2
                lo, hi = min(lo_in, hi_in), max(lo_in, hi_in)
                raw[c] = min(max(base + value * e.step * (hi_in - lo_in), lo), hi)
            else:
                raw[c] = value

    def feed_events_fast(self, events) -> bool:
        """Write a frame's events straight into the raw values, when they are all continuous and each control
        is known to drive one plain channel (or none). Returns False, having changed nothing, when the frame
        needs the general way: another kind of event, a control not seen before or driving several channels,
        a non-finite value."""
        if not self._device_filters:
            return self._write(events, None) is not None
        raw = self.raw
        snap = raw[:]
        try:
            dev = None
            routes: dict[str, int] = {}
            for ev in events:
                if ev.device is not dev:
                    dev = ev.device
                    routes = self.fast_routes(dev)
                if ev.kind != "continuous":
                    raw[:] = snap
                    return False
                raw[routes[ev.control]] = ev.value
        except (KeyError, TypeError):
            raw[:] = snap
            return False
        s = sum(raw)
        if s - s != 0.0:  # NaN or infinite somewhere: a value not seen yet (NaN), or a bad one from these events
            for ev in events:
                if not _finite(ev.value):
                    raw[:] = snap
                    return False
        return True

    def _make_writer(self) -> Callable:
        """``write(events, limits)``: :meth:`feed_events_fast` for a mapping with no device filters, then (with
        ``limits``) the clamped frame, in one call: the engine's common frame. Returns None, having changed
        nothing, when the events need the general way (else True, or the frame's coefficients). A steady
        scalar frame has this loop written into it (``fstable``), which :attr:`frame_events` then is."""
        raw = self.raw
        routes = self._fast_any
        impl = self._impl

        def write(events, limits: Limits | None):
            snap = raw[:]
            try:
                for ev in events:
                    if ev.kind != "continuous":
                        raw[:] = snap
                        return None
                    raw[routes[ev.control]] = ev.value
            except (KeyError, TypeError):
                raw[:] = snap
                return None
            s = sum(raw)
            if s - s != 0.0:  # NaN or infinite somewhere: a value not seen yet (NaN), or a bad one from these
                for ev in events:
                    if not _finite(ev.value):
                        raw[:] = snap
                        return None
            return True if limits is None else impl.run(limits)

        return write

    # ---------------------------------------------------------------- one frame
    def prepare(self, dt: float) -> None:
        """Set the frame period (the filters' and envelopes' factors depend on it)."""
        if dt != self._dt:
            self._dt = dt
            self._impl.set_dt(dt)

    def values(self, dt: float):
        """Advance one frame of ``dt`` seconds: the (k,) coefficients as the path holds them (a list of floats
        on the scalar path, a float64 array on the numpy one), unclamped and always finite."""
        if dt != self._dt:
            self.prepare(dt)
        return self._impl.run(None)

    def clamped(self, dt: float, limits: Limits) -> np.ndarray:
        """Advance one frame and return the float32 coefficients clamped as :meth:`FaceModel.clamp` does (the
        box of ``limits``, then its ball): the engine's frame in one go."""
        if dt != self._dt:
            self.prepare(dt)
        return self._impl.run(limits)

    @property
    def run(self) -> Callable:
        """The frame itself for the prepared period, ``run(limits) -> float32 coefficients`` (``run(None)``:
        the unclamped values): what :meth:`clamped` calls, for a caller that prepares the period once."""
        return self._impl.run

    def evaluate(self, dt: float) -> np.ndarray:
        """Advance one frame of ``dt`` seconds and return the (k,) coefficients the mapping asks for."""
        return np.array(self.values(dt), dtype=np.float64)

    def _fix(self, out):
        """Replace non-finite coefficients by :attr:`fallback` (counted in :attr:`nonfinite_out`)."""
        with np.errstate(all="ignore"):
            vals = np.asarray(out, dtype=np.float64)
        bad = ~np.isfinite(vals)
        count = int(bad.sum())
        self._replaced += count
        if self.on_replaced is not None:
            self.on_replaced(count)
        vals = np.where(bad, self.fallback, vals)
        return vals.tolist() if isinstance(out, list) else vals

    @property
    def active(self) -> np.ndarray:
        """(k,) bool: the components that some channel with a value (or a sounding button) moves."""
        if self._frame[0] == 0:
            return np.zeros(self.k, bool)
        observed = self._impl.observed()
        if observed is None:  # every channel observed
            return self._moved.copy()
        return (self.weights[observed] != 0).any(axis=0)

    def source(self) -> str:
        """The generated Python this state runs (for reading what a mapping compiles to)."""
        return self._impl.source()


# ------------------------------------------------------------------------------------------------- scalar path


class _Source:
    """Lines of generated Python, and the constants they name (non-finite ones, which have no literal)."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.consts: dict[str, object] = {}  # floats, and the float32 packer

    def lit(self, x: float) -> str:
        """A float as source text (exact: repr round-trips), or the name of a constant for a non-finite one."""
        x = float(x)
        if math.isfinite(x):
            return repr(x)
        name = f"_K{len(self.consts)}"
        self.consts[name] = x
        return name

    def __call__(self, indent: int, text: str) -> None:
        self.lines.append("    " * indent + text)


class _ScalarFrame:
    """The scalar path: the mapping as generated straight-line Python over plain floats, one function for the
    start-up frames (unseen channels, unprimed filters, pick-up faders waiting) and a leaner one for the rest,
    which also clamps. Filter states and button levels live in the functions' closure; the frame period's
    factors are written in, so a new period compiles anew (the engine's never changes)."""

    def __init__(self, st: MappingState) -> None:
        self.st = st
        chans = st.chans
        self.filt = [c for c, ch in enumerate(chans) if ch.entry.smoothing is not None]
        self.buttons = [c for c, ch in enumerate(chans) if ch.entry.button is not None]
        self.pickup = [c for c, ch in enumerate(chans) if ch.entry.takeover == "pickup"]
        # every output lies within its range (a points curve: within its values mapped onto that range), a
        # filter within what it was fed: a bound on each steady component, for the overflow check and the box
        bmax = []
        for ch in chans:
            e = ch.entry
            ymax = max([1.0] + [abs(y) for _, y in e.points])
            bmax.append(abs(e.output[0]) + abs(e.output[1] - e.output[0]) * ymax)
        with np.errstate(all="ignore"):
            bound = np.abs(st.weights).T @ np.array(bmax) if st.n else np.zeros(st.k)
        self.bound = bound
        self.bounded = bool(np.isfinite(bound).all() and (bound < 1e300).all())
        self._compiled: dict[float, tuple] = {}
        self._code = None
        self.fstable: Callable | None = None
        self.want_fstable = st._fast_ok
        """Whether to generate ``fstable`` (not where the fast way in is not taken, nor for a hybrid that hands
        a steady state over to the numpy plan)."""
        self.tight: list[float] = [_INF] * st.k
        self._getstate = None
        self._dt: float | None = None
        self.steady = False
        self.run: Callable = self._unprepared
        self.on_ready: Callable[[], None] | None = None  # called when the state becomes steady
        self.use_native = st.native
        self.native = None
        """The compiled steady frame (:mod:`puppet.live._frame`) while it runs: it holds the filter states."""

    def _unprepared(self, limits: Limits | None):
        raise RuntimeError("MappingState.prepare(dt) first")

    def reset(self, held: list[float]) -> None:
        nf, nb, npk = len(self.filt), len(self.buttons), len(self.pickup)
        self.X = [math.nan] * nf  # filtered value, NaN until the first sample
        self.D = [0.0] * nf  # its speed
        self.L = [0.0] * nb  # button levels
        self.PK = [False] * npk  # picked up
        self.H = [held[c] for c in self.pickup]
        self.LS = [0.0] * npk  # side of the held value the fader was last on
        self.steady = False
        self._getstate = None
        if self._code is not None:
            self._bind()

    def set_dt(self, dt: float) -> None:
        old = self._dt
        self._dt = dt
        if old is not None and self._getstate is not None:  # the speeds are kept times tb, which scales with dt
            self._state()
            self.D[:] = [d * (dt / old) for d in self.D]
            self._getstate = None
        got = self._compiled.get(dt)
        if got is None:
            text, consts = _scalar_source(self, dt)
            spec = _native_spec(self, dt) if self.use_native else None
            got = (compile(text, "<mapping>", "exec"), consts, text, spec)
            if len(self._compiled) > 8:
                self._compiled.clear()
            self._compiled[dt] = got
        self._code = got
        self.tight = _box_bounds(self, dt)
        self._bind()

    def _state(self) -> None:
        """Read the filter states and button levels back from the running functions."""
        if self._getstate is not None:
            self.X[:], self.D[:], self.L[:] = self._getstate()

    def _bind(self) -> None:
        st = self.st
        self._state()
        code, consts = self._code[:2]
        ns: dict = {
            "_sqrt": math.sqrt, "_INF": _INF, "_interp": _interp, "_array": np.array, "_F32": _F32,
            "_fix": st._fix, "_slow": self._slow, "_ready": self._ready, "_boxed": self._boxed,
        }  # fmt: skip
        ns.update(consts)
        exec(code, ns)
        self.transient, self.stable, self.fstable, self._getstate = ns["_make"](
            st.raw, st.pressed, st.latched, st.touched, st._frame, self.X, self.D, self.L, self.PK, self.H,
            self.LS, np.zeros(st.k, _F32), st._fast_any,
        )  # fmt: skip
        self.native = None
        self.run = self.stable if self.steady else self._starting
        if self.steady:
            self._go_native()
        st._refresh_fused()

    def _go_native(self) -> None:
        """Hand the steady frame to the compiled one (where it is built and fits the mapping), the filter
        states with it: from now on it computes the frames, the same values bit for bit."""
        if not self.use_native or self._code is None:
            return
        st = self.st
        spec = self._code[3]
        X, D, L = self._getstate()
        fr = _native.Frame(
            spec.chans, spec.comps, spec.points, spec.groups, spec.mode_max, self.bounded, st.raw, st._fast_any,
            st._frame, st.pressed, st.latched, np.zeros(st.k, _F32), X, D, L, self._on_limits, self._slow,
        )  # fmt: skip
        self.native = fr
        self._getstate = fr.getstate
        self.run = fr.stable
        if self.fstable is not None:
            self.fstable = fr.fstable

    def _on_limits(self, limits: Limits) -> tuple[bool, float, list[float]]:
        """What the compiled frame reads of a Limits object (once per object): whether the box can bite, the
        radius, the per-component limits."""
        return self._boxed(limits), limits.max_norm, limits.values

    def fused_now(self) -> Callable | None:
        """The generated frame that takes the events itself (``fstable(events, limits)``), once steady."""
        return self.fstable if self.steady else None

    def _boxed(self, limits: Limits) -> bool:
        """Whether the box can move a steady frame's values: not when each component's bound is inside (the
        generous bound, or the tight one of :func:`_box_bounds`, which takes the rounding into account: a
        component on its bound exactly, as a fader onto a component whose limit is its output range)."""
        values = limits.values
        return any(float(b) > v for b, v in zip(self.bound, values, strict=False)) and any(
            b > v for b, v in zip(self.tight, values, strict=False)
        )

    def _ready(self) -> None:
        self.steady = True
        self.run = self.stable
        if self.on_ready is not None:
            self.on_ready()
        self._go_native()
        self.st._refresh_fused()

    def _starting(self, limits: Limits | None):
        """A start-up frame (then the clamp, as the stable frame does it)."""
        vals = self.transient()
        if limits is None:
            return vals
        return np.array(clamp_list(vals, limits.values, limits.max_norm), dtype=_F32)

    def _slow(self, vals: list[float], limits: Limits | None):
        """A frame whose sum is not finite: replace, then (for the engine) clamp the general way."""
        vals = self.st._fix(vals)
        return vals if limits is None else np.array(clamp_list(vals, limits.values, limits.max_norm), dtype=_F32)

    def observed(self) -> np.ndarray | None:
        st = self.st
        if self.steady and not self.buttons:
            return None
        self._state()
        raw = st.raw
        obs = np.array([raw[c] == raw[c] for c in range(st.n)], bool)
        for i, c in enumerate(self.buttons):
            obs[c] = obs[c] or self.L[i] > 0
        return obs

    def source(self) -> str:
        return self._code[2] if self._code else ""


def _groups(st: MappingState) -> list[list[int]]:
    """The channels in the order a steady frame works them out: each alone, or an x/y circle's two together at
    the first of them (the generated code and the compiled frame both follow it)."""
    out: list[list[int]] = []
    done: set[int] = set()
    for c in range(st.n):
        if c not in done:
            group = [c] if st.pair[c] < 0 else sorted((c, st.pair[c]))
            done.update(group)
            out.append(group)
    return out


def _terms(st: MappingState) -> list[list[tuple[int, float]]]:
    """Per component, the channels that move it and their weights, in the mapping's order (the order their
    contributions are added or compared in)."""
    chans = st.chans
    return [
        sorted(
            ((c, float(ch.weights[j])) for c, ch in enumerate(chans) if ch.weights[j] != 0),
            key=lambda cw: chans[cw[0]].index,
        )
        for j in range(st.k)
    ]


def _scalar_source(fr: _ScalarFrame, dt: float) -> tuple[str, dict[str, object]]:
    """Python source of ``_make(state) -> (transient, stable, fstable, getstate)`` for this mapping at period
    ``dt``, and the named constants it uses.

    Each channel becomes a few lines with its constants written in: the input range and clip, invert, deadzone,
    curve, output range, x/y circle, button envelope, One Euro filter, pick-up; then each component sums (or
    picks) the channels that move it. ``transient()`` checks which channels have a value; ``stable(limits)``
    assumes they all have and also clamps (``stable(None)``: it does not); ``fstable(events, limits)`` is
    ``stable`` taking the frame's events first, the writer's way (:meth:`MappingState._make_writer`: None,
    nothing changed, when they need the general way), for the engine (None where the fast way in is not
    taken: device filters, priority). The clamp reads a Limits object's values into the closure once, leaves
    the box out where no component can pass its limit (:func:`_box_bounds`) and writes float32 by ``struct``
    where the moved components lie close together (:func:`_f32_lines`)."""
    st = fr.st
    filt, buttons, pickup = fr.filt, fr.buttons, fr.pickup
    chans = st.chans
    n, k = st.n, st.k
    src = _Source()
    L = src.lit
    ppos = {c: i for i, c in enumerate(pickup)}
    prios = [chans[c].entry.priority for c in range(n)]
    fconst = {c: dt_constants(chans[c].entry.smoothing, dt) for c in filt}
    rates = {c: _rates(chans[c].entry, dt) for c in buttons}
    cells = [f"x{c}" for c in filt] + [f"d{c}" for c in filt] + [f"l{c}" for c in buttons]
    terms_of = dict(enumerate(_terms(st)))
    moved = [j for j in range(k) if terms_of[j]]
    uses = [sum(1 for j in moved for c, _ in terms_of[j] if c == cc) for cc in range(n)]

    def body(steady: bool, events: bool = False) -> None:
        w = src
        if cells:
            w(2, "nonlocal " + ", ".join(cells))
        if events:  # the writer's loop (MappingState._make_writer) written in: the frame takes its events itself
            w(2, "SN = R[:]")
            w(2, "try:")
            w(3, "for ev in EV:")
            w(4, 'if ev.kind != "continuous":')
            w(5, "R[:] = SN")
            w(5, "return None")
            w(4, "R[RT[ev.control]] = ev.value")
            w(2, "except (KeyError, TypeError):")
            w(3, "R[:] = SN")
            w(3, "return None")
            # steady, every channel but the buttons (whose raw slot is never written) holds a finite value, the
            # spare slot too: a sum that is not finite means a non-finite value among the events (or an overflow)
            w(2, "".join(f"r{c}, " for c in range(n)) + "_sink, = R")
            w(2, "gs = " + "".join(f"r{c} + " for c in range(n) if chans[c].entry.button is None) + "_sink")
            w(2, "if gs - gs != 0.0:")
            w(3, "for ev in EV:")
            w(4, "gs = ev.value")
            w(4, "if gs - gs != 0.0:")
            w(5, "R[:] = SN")
            w(5, "return None")
            w(2, "FR[0] += 1")
        else:
            w(2, "FR[0] += 1")
            if n:
                w(2, "".join(f"r{c}, " for c in range(n)) + "_sink = R")
        for group in _groups(st):
            for g in group:
                # numbers only: no text of the mapping file ever enters generated code, not even a comment
                w(2, f"# channel {g}: control {chans[g].j} of entry {chans[g].index}")
                _shape_lines(src, chans[g], g, steady, paired=len(group) == 2)
            e = chans[group[0]].entry
            if len(group) == 2 and e.bipolar:
                a, b = group
                lo, hi = e.output
                mid, half = L((lo + hi) / 2.0), L((hi - lo) / 2.0)
                w(2, f"rr = _sqrt(s{a} * s{a} + s{b} * s{b})")
                w(2, "if rr > 1.0:")
                w(3, "sc = 1.0 / rr")
                w(3, f"o{a} = {mid} + s{a} * sc * {half}")
                w(3, f"o{b} = {mid} + s{b} * sc * {half}")
            for g in group:
                _late_lines(src, chans[g], g, steady, fconst, rates, ppos)
        name = {}
        for j in moved:
            t = terms_of[j]
            if steady and len(t) == 1 and t[0][1] == 1.0 and uses[t[0][0]] == 1 and st.combine != "priority":
                name[j] = f"o{t[0][0]}"  # the channel's own output is the component
            else:
                _combine_lines(src, t, j, st.combine, steady, prios)
                name[j] = f"y{j}"
        listing = "[" + ", ".join(name.get(j, "0.0") for j in range(k)) + "]"
        guard = " + ".join(name[j] for j in moved) or "0.0"
        if not steady:
            ready = [f"r{c} == r{c}" for c in range(n) if chans[c].entry.button is None]
            ready += [f"PK[{i}]" for i in range(len(pickup))]
            if ready:
                w(2, "if " + " and ".join(ready) + ":")
                w(3, "_ready()")
            else:
                w(2, "_ready()")
            w(2, f"g = {guard}")
            w(2, f"return {listing} if g - g == 0.0 else _fix({listing})")
            return
        if not fr.bounded:  # the sums might overflow: check them
            w(2, f"g = {guard}")
            w(2, "if g - g != 0.0:")
            w(3, f"return _slow({listing}, LIM)")
        if not events:  # the frame that takes its events is the engine's, always clamped
            w(2, "if LIM is None:")
            w(3, f"return {listing}")
        # the clamp, as FaceModel.clamp: the box (when it can bite), then the ball; the limits as the frame reads
        # them (the moved components' limits and their negations, the radius and its square) are read into the
        # closure once per Limits object, by _limits
        w(2, "if LIM is not LB0:")
        w(3, "_limits(LIM)")
        if moved:
            w(2, "if BX:")
            for j in moved:
                v = name[j]
                w(3, f"if {v} < mn{j}:")
                w(4, f"{v} = mn{j}")
                w(3, f"if {v} > mx{j}:")
                w(4, f"{v} = mx{j}")
        # float32 out: the moved components written into a float32 buffer (its others stay zero), then copied
        w(2, "n2 = " + (" + ".join(f"{name[j]} * {name[j]}" for j in moved) or "0.0"))
        w(2, "if n2 > RR:")
        w(3, "f = RM / _sqrt(n2)")
        _f32_lines(src, 3, moved, {j: f"{name[j]} * f" for j in moved})
        w(3, "return B32.copy()")
        _f32_lines(src, 2, moved, name)
        w(2, "return B32.copy()")

    src(0, "def _make(R, PR, LT, TO, FR, X, D, Lv, PK, H, LS, B32, RT):")
    src(1, "MV = memoryview(B32)")
    bounds = [f"mx{j}" for j in moved] + [f"mn{j}" for j in moved]
    src(1, "LB0 = None")  # the Limits object the closure's limits were read from
    src(1, "BX = True")  # whether the box can bite
    src(1, "RM = RR = " + " = ".join(bounds + ["0.0"]))
    src(1, "def _limits(LIM):")
    src(2, "nonlocal " + ", ".join(["LB0", "BX", "RM", "RR"] + bounds))
    src(2, "LB0 = LIM")
    src(2, "BX = _boxed(LIM)")
    src(2, "RM = LIM.max_norm")
    src(2, "RR = RM * RM")
    src(2, "lims = LIM.values")
    for j in moved:
        src(2, f"mx{j} = lims[{j}]")
        src(2, f"mn{j} = -lims[{j}]")
    if filt:
        src(1, "".join(f"x{c}, " for c in filt) + "= X")
        src(1, "".join(f"d{c}, " for c in filt) + "= D")
    if buttons:
        src(1, "".join(f"l{c}, " for c in buttons) + "= Lv")
    src(1, "def transient():")
    body(False)
    src(1, "def stable(LIM):")
    body(True)
    if fr.want_fstable:  # the stable frame that takes the frame's events itself (MappingState._make_writer)
        src(1, "def fstable(EV, LIM):")
        body(True, events=True)
    else:
        src(1, "fstable = None")
    src(1, "def getstate():")
    src(2, "return [" + ", ".join(f"x{c}" for c in filt) + "], [" + ", ".join(f"d{c}" for c in filt) + "], [")
    src(3, ", ".join(f"l{c}" for c in buttons) + "]")
    src(1, "return transient, stable, fstable, getstate")
    return "\n".join(src.lines) + "\n", src.consts


@dataclass(frozen=True)
class _NativeSpec:
    """The table the compiled steady frame (:mod:`puppet.live._frame`) is made from, with the constants the
    generated steady code writes in (:func:`_shape_lines`, :func:`_late_lines`, :func:`_combine_lines`), the
    same doubles. ``chans``: per channel ``(flags, curve, filter index or -1, in_lo, in_scale, deadzone, its
    gain, expo, out_lo, span, mid, half, c1 * tb, c2, tn, first point, points, button level index or -1, its
    rise and fall a frame)``; ``comps``: per moved component ``(j, ((channel, weight), ...))`` in the mapping's
    order; ``points``: the points curves' tables end to end, ``(xs, ys)``; ``groups``: ``(a, b or -1, circle)``
    in the order the generated code works the channels out (an x/y pair together, limited to the unit circle
    where its entry is bipolar)."""

    chans: tuple
    comps: tuple
    points: tuple
    groups: tuple
    mode_max: bool


_NF_LO, _NF_SCALE, _NF_INVERT, _NF_DEADZONE, _NF_BIPOLAR, _NF_SMOOTH, _NF_SPEED = 1, 2, 4, 8, 16, 32, 64
_NF_BUTTON, _NF_TOGGLE = 128, 256
# the compiled frame's channel flags and curves (puppet/live/_frame.c)
_NC_CURVES = {"linear": (0, 0), "expo": (1, 2), "s-curve": (3, 4), "points": (5, 5)}


def _native_spec(fr: _ScalarFrame, dt: float) -> _NativeSpec:
    """The compiled frame's table for this mapping at period ``dt`` (one that does not combine by priority)."""
    st = fr.st
    chans = st.chans
    filt = {c: i for i, c in enumerate(fr.filt)}
    levels = {c: i for i, c in enumerate(fr.buttons)}
    xs: list[float] = []
    ys: list[float] = []
    rows = []
    for c, ch in enumerate(chans):
        e = ch.entry
        lo, hi = e.input
        scale = 1.0 / (hi - lo)
        flags = (_NF_LO if lo != 0.0 else 0) | (_NF_SCALE if scale != 1.0 else 0)
        flags |= (_NF_INVERT if e.invert else 0) | (_NF_BIPOLAR if e.bipolar else 0)
        flags |= _NF_DEADZONE if e.deadzone > 0 else 0
        dz, dzgain = (float(e.deadzone), 1.0 / (1.0 - e.deadzone)) if e.deadzone > 0 else (0.0, 1.0)
        ex = float(e.expo)
        curve = _NC_CURVES[e.curve][0 if ex == 2.0 else 1]
        p0, npts = len(xs), 0
        if e.curve == "points":
            xs += [float(x) for x, _ in e.points]
            ys += [float(y) for _, y in e.points]
            npts = len(e.points)
        olo, ohi = e.output
        c1tb = c2 = tn = 0.0
        up = dn = 0.0
        if e.button is not None:
            flags |= _NF_BUTTON | (_NF_TOGGLE if e.button == "toggle" else 0)
            up, dn = _rates(e, dt)
        if e.smoothing is not None:
            c1, c2, tb, _tm, tn = dt_constants(e.smoothing, dt)
            flags |= _NF_SMOOTH | (_NF_SPEED if tb != 0.0 else 0)
            c1tb = c1 * tb
        rows.append(
            (flags, curve, filt.get(c, -1), float(lo), scale, dz, dzgain, ex, float(olo), float(ohi - olo),
             (olo + ohi) / 2.0, (ohi - olo) / 2.0, c1tb, c2, tn, p0, npts, levels.get(c, -1), up, dn)
        )  # fmt: skip
    comps = [(j, tuple(t)) for j, t in enumerate(_terms(st)) if t]
    groups = []
    for g in _groups(st):  # (a, b or -1, whether the pair is held to the unit circle: a bipolar x/y entry)
        pair = len(g) == 2
        groups.append((g[0], g[1] if pair else -1, int(pair and bool(chans[g[0]].entry.bipolar))))
    return _NativeSpec(tuple(rows), tuple(comps), (xs, ys), tuple(groups), st.combine == "max")


def _box_bounds(fr: _ScalarFrame, dt: float) -> list[float]:
    """Per component, a bound on the magnitude of a steady frame's value as the generated code computes it,
    rounding included (infinite where none is worked out): what lets the clamp leave the box out when a
    component can reach its limit but never pass it.

    A channel's output ``lo + u * span`` (the literals of :func:`_shape_lines`) with ``u`` in [0, 1] lies
    between ``lo`` and ``lo + span`` as rounded, the rounding being monotonic; ``u`` stays in [0, 1] through
    the clip, an invert, a square (``expo`` of 2), an s-curve (``p / (p + q)`` with ``q >= 0``) and a button's
    level, not through a deadzone, other exponents, a points table or a circle, left out. The One Euro step
    ``x + (o - x) - (o - x) / den`` (as computed: ``o - fl(fl(o - x) / den)``) stays between ``x`` and ``o``
    when ``den >= tn >= 1 + 1e-9``: the step it takes off ``o`` is at most ``(1 + 2^-53)^2 / tn`` of
    ``|o - x|``, less than all of it. A component's bound is then its terms' bounds (times their weights)
    added in the generated code's order, rounding being monotonic; a max or priority pick, the largest."""
    st = fr.st
    chans = st.chans
    chan: list[float] = []
    for c, ch in enumerate(chans):
        e = ch.entry
        ok = e.button is not None or (
            not e.bipolar
            and e.deadzone == 0
            and (e.curve in ("linear", "s-curve") or (e.curve == "expo" and e.expo == 2.0))
        )
        if ok and e.smoothing is not None:
            ok = dt_constants(e.smoothing, dt)[4] >= 1.0 + 1e-9
        if not ok or st.pair[c] >= 0:
            chan.append(_INF)
            continue
        lo = float(e.output[0])
        hi = lo + float(e.output[1] - e.output[0])  # as the generated code: lo + u * span at u = 1
        chan.append(max(abs(lo), abs(hi)))
    out = []
    for j in range(st.k):
        terms = sorted(
            ((c, float(chans[c].weights[j])) for c in range(st.n) if chans[c].weights[j] != 0),
            key=lambda cw: chans[cw[0]].index,
        )
        b = 0.0
        for c, wt in terms:
            t = chan[c] if wt == 1.0 else chan[c] * abs(wt)
            b = b + t if st.combine == "add" else max(b, t)
        out.append(b if b == b else _INF)
    return out


def _f32_lines(w: _Source, ind: int, moved: list[int], value: dict[int, str]) -> None:
    """Write the moved components' values into the float32 buffer ``B32`` (through its memoryview ``MV``): one
    store each, or, where they lie close together, one ``struct`` pack over their span (the components between
    them, never moved, written as the zeros they are). Either is a C cast to float32, as ``astype`` does."""
    if not moved:
        return
    lo, hi = moved[0], moved[-1]
    span = hi - lo + 1
    if 150 + 13 * span >= 47 * len(moved):  # what each costs, in ns on a 2-core machine: the stores win
        for j in moved:
            w(ind, f"MV[{j}] = {value[j]}")
        return
    w.consts["_P32"] = struct.Struct(f"{span}f").pack_into
    w(ind, f"_P32(MV, {4 * lo}, " + ", ".join(value.get(j, "0.0") for j in range(lo, hi + 1)) + ")")


def _shape_lines(w: _Source, ch: _Channel, c: int, steady: bool, paired: bool) -> None:
    """Input range to the shaped output ``o{c}`` (and, for a circle, the signed position ``s{c}``). The steady
    frame works on the raw value's own name, the start-up frame on a copy (it checks the raw value later)."""
    e = ch.entry
    L = w.lit
    if e.button is not None:
        return
    lo, hi = e.input
    scale = 1.0 / (hi - lo)
    r = f"r{c}"
    u = r if steady else "u"
    ind = 2
    if not steady:
        w(2, f"if {r} == {r}:")
        ind = 3
    x = r
    if lo != 0.0:
        x = f"({x} - {L(lo)})"
    if scale != 1.0:
        x = f"{x} * {L(scale)}"
    if x != u:
        w(ind, f"{u} = {x}")
    w(ind, f"if {u} < 0.0:")
    w(ind + 1, f"{u} = 0.0")
    w(ind, f"elif {u} > 1.0:")
    w(ind + 1, f"{u} = 1.0")
    if not steady:
        w(2, "else:")
        w(3, "u = 0.0")
    bip = e.bipolar
    if bip:
        w(2, f"s = -(2.0 * {u} - 1.0)" if e.invert else f"s = 2.0 * {u} - 1.0")
        w(2, "sg = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)")
        w(2, f"{u} = abs(s)")
    elif e.invert:
        w(2, f"{u} = 1.0 - {u}")
    if e.deadzone > 0:
        w(2, f"{u} = {u} - {L(e.deadzone)}")
        w(2, f"if {u} < 0.0:")
        w(3, f"{u} = 0.0")
        w(2, f"{u} = {u} * {L(1.0 / (1.0 - e.deadzone))}")
    ex = e.expo
    if e.curve == "expo":
        w(2, f"{u} = {u} * {u}" if ex == 2.0 else f"{u} = {u} ** {L(ex)}")
    elif e.curve == "s-curve":
        if ex == 2.0:
            w(2, f"q = 1.0 - {u}")
            w(2, f"p = {u} * {u}")
            w(2, f"{u} = p / (p + q * q)")
        else:
            w(2, f"p = {u} ** {L(ex)}")
            w(2, f"q = p + (1.0 - {u}) ** {L(ex)}")
            w(2, f"{u} = p / (q if q > 1e-300 else 1e-300)")
    elif e.curve == "points":
        xs = "(" + "".join(f"{L(x)}, " for x, _ in e.points) + ")"
        ys = "(" + "".join(f"{L(y)}, " for _, y in e.points) + ")"
        w(2, f"{u} = _interp({u}, {xs}, {ys})")
    olo, ohi = e.output
    if bip:
        w(2, f"s{c} = sg * {u}")
        w(2, f"o{c} = {L((olo + ohi) / 2.0)} + s{c} * {L((ohi - olo) / 2.0)}")
    else:
        if paired:
            w(2, f"s{c} = {u}")
        w(2, f"o{c} = {L(olo)} + {u} * {L(ohi - olo)}")


def _late_lines(w: _Source, ch: _Channel, c: int, steady: bool, fconst, rates, ppos) -> None:
    """Button envelope, One Euro filter and pick-up for channel ``c``; leaves ``o{c}`` and, while not steady,
    ``n{c}`` (whether it contributes)."""
    e = ch.entry
    L = w.lit
    olo, ohi = e.output
    if e.button is not None:
        up, dn = rates[c]
        on = f"LT[{c}]" if e.button == "toggle" else f"PR[{c}]"
        w(2, f"if {on}:")
        w(3, f"l{c} = l{c} + {L(up)}")
        w(3, f"if l{c} > 1.0:")
        w(4, f"l{c} = 1.0")
        w(2, "else:")
        w(3, f"l{c} = l{c} - {L(dn)}")
        w(3, f"if l{c} < 0.0:")
        w(4, f"l{c} = 0.0")
        w(2, f"o{c} = {L(olo)} + l{c} * {L(ohi - olo)}")
        seen = "True"
    else:
        seen = "True" if steady else f"r{c} == r{c}"
    if not steady:
        w(2, f"n{c} = {seen}")
    if e.smoothing is not None:
        c1, c2, tb, _tm, tn = fconst[c]
        ind = 2
        if not steady and seen != "True":
            w(2, f"if n{c}:")
            ind = 3
        if not steady:
            w(ind, f"if x{c} != x{c}:")
            w(ind + 1, f"x{c} = o{c}")
        w(ind, f"st = o{c} - x{c}")
        if tb == 0.0:  # no speed term: a fixed cutoff
            w(ind, f"o{c} = x{c} = o{c} - st / {L(tn)}")
        else:  # the speed is kept times tb, the factor it enters the cutoff with
            w(ind, f"d{c} = {L(c1 * tb)} * st + {L(c2)} * d{c}")
            w(ind, f"o{c} = x{c} = o{c} - st / ({L(tn)} + (d{c} if d{c} >= 0.0 else -d{c}))")
    if e.takeover == "pickup" and not steady:
        i = ppos[c]
        w(2, f"if not PK[{i}]:")
        w(3, f"dd = o{c} - H[{i}]")
        w(3, "sd = 1.0 if dd > 0.0 else (-1.0 if dd < 0.0 else 0.0)")
        w(3, f"if n{c}:")
        w(4, f"if sd == 0.0 or (LS[{i}] != 0.0 and sd != LS[{i}]):")
        w(5, f"PK[{i}] = True")
        w(4, f"LS[{i}] = sd")
        w(3, f"if not PK[{i}]:")
        w(4, f"o{c} = H[{i}]")
        w(4, f"n{c} = True")


def _combine_lines(
    w: _Source, terms: list[tuple[int, float]], j: int, combine: str, steady: bool, prios: list[int]
) -> None:
    """Component ``j`` as ``y{j}``, from its channels ``terms`` [(channel, weight)], in the mapping's order."""
    L = w.lit

    def value(c: int, wt: float) -> str:
        return f"o{c}" if wt == 1.0 else f"o{c} * {L(wt)}"

    def contrib(c: int, wt: float) -> str:
        return value(c, wt) if steady else f"({value(c, wt)} if n{c} else 0.0)"

    if combine == "add" or (combine == "max" and len(terms) == 1):
        w(2, f"y{j} = " + " + ".join(contrib(c, wt) for c, wt in terms))
        return
    if combine == "max":
        w(2, f"y{j} = {contrib(*terms[0])}")
        for c, wt in terms[1:]:
            w(2, f"t = {contrib(c, wt)}")
            w(2, f"if abs(t) > abs(y{j}):")
            w(3, f"y{j} = t")
        return
    # priority: the highest-priority active channel wins; ties go to the latest touched, then the first
    w(2, "br = -_INF")
    w(2, f"y{j} = 0.0")
    for c, wt in terms:
        e_rank = f"{L(float(prios[c]) * 1e9)} + TO[{c}]"
        cond = "" if steady else f"n{c} and "
        w(2, f"if {cond}{e_rank} > br:")
        w(3, f"br = {e_rank}")
        w(3, f"y{j} = {value(c, wt)}")


# ------------------------------------------------------------------------------------------------- numpy path


def _runs(keys: list) -> list[tuple[int, int]]:
    """[start, stop) of each run of equal consecutive keys."""
    out = []
    i = 0
    while i < len(keys):
        j = i
        while j < len(keys) and keys[j] == keys[i]:
            j += 1
        out.append((i, j))
        i = j
    return out


class _NumpyFrame:
    """The numpy path. Channels lie in runs (smoothed first, like curves together) so that a stage is one call
    over a slice, and values are kept as positions y in [0, 1] of each output range (out = lo + span * y), the
    One Euro filter included (its speed term scaled by the span: the same filter), so that the output ranges
    fold into the combining matrix. Once the state is steady, a mapping of plain channels (no buttons, circles,
    bipolar inputs or deadzones) runs a generated plan of about twenty calls; otherwise a masked frame runs.

    Buffers: ``G = [y (n) | spare (1) | scratch (ns) | filter state (nf) | 1]``: the raw values (the list the
    events land in, its last slot for unmapped controls) are copied into ``RVb`` and clipped into
    ``G[:n + 1]``, and the combining matrix ``WAT`` maps ``G[nf:]`` (unsmoothed y, spare, scratch, filtered y,
    1) to the coefficients. The filter's speed lives in one of two complex buffers, the lean plan alternating
    between them (two plans, one per buffer)."""

    def __init__(self, st: MappingState) -> None:
        self.st = st
        chans = st.chans
        n, k = st.n, st.k
        f = np.float64
        E = [ch.entry for ch in chans]
        self.in_lo = np.array([e.input[0] for e in E], f)
        in_hi = np.array([e.input[1] for e in E], f)
        self.scale = 1.0 / (in_hi - self.in_lo)
        self.out_lo = np.array([e.output[0] for e in E], f)
        self.span = np.array([e.output[1] for e in E], f) - self.out_lo
        self.bipolar = np.array([e.bipolar for e in E], bool)
        self.invert = np.array([e.invert for e in E], bool)
        self.deadzone = np.array([e.deadzone for e in E], f)
        self.dz_gain = 1.0 / (1.0 - self.deadzone)
        self.is_button = np.array([e.button is not None for e in E], bool)
        self.toggle = np.array([e.button == "toggle" for e in E], bool)
        self.pickup = np.array([e.takeover == "pickup" for e in E], bool)
        self.priority = np.array([float(e.priority) for e in E], f)
        self.pair = np.array(st.pair, np.int64)
        self.nf = nf = sum(e.smoothing is not None for e in E)  # the smoothed channels come first
        self.nb = int(self.is_button.sum())
        self.any_dz = bool((self.deadzone > 0).any())
        self.any_pair = bool((self.pair >= 0).any())
        self.plain = not (self.nb or self.any_pair or self.bipolar.any() or self.any_dz)
        # curve runs, never across the smoothed block's end (one call each)
        keys = [(E[c].smoothing is None, E[c].button is not None, chans[c].curve_key) for c in range(n)]
        self.curve_runs: list[tuple] = []
        for a, b in _runs(keys):
            e = E[a]
            if e.button is not None or e.curve == "linear":
                continue
            pts = (tuple(x for x, _ in e.points), tuple(y for _, y in e.points)) if e.curve == "points" else None
            self.curve_runs.append((e.curve, a, b, e.expo, pts))
        last = self.curve_runs[-1] if self.curve_runs else None
        fuse = last is not None and last[0] == "s-curve" and last[3] == 2.0 and last[2] == n
        self.ns = ns = (last[2] - last[1]) if fuse else 0  # scratch after the last run and the spare: one square
        self.invert_runs = [
            (a, b) for a, b in _runs(self.invert.tolist()) if self.invert[a] and not self.bipolar[a]
        ]
        self.inverse = np.argsort(np.array([ch.index for ch in chans], np.int64))  # mapping order -> this order
        W = st.weights
        self.nonzero = W != 0
        self.G = np.zeros(n + 1 + ns + nf + 1)
        self.G[-1] = 1.0
        self.Y = self.G[:n]
        self.Y1 = self.G[: n + 1]
        self.Yx = self.G[: n + 1 + ns]
        self.X = self.G[n + 1 + ns : n + 1 + ns + nf]
        self.GC = self.G[nf:]
        WA = np.zeros((len(self.GC), k))
        sw = self.span[:, None] * W
        nu = n - nf
        WA[:nu] = sw[nf:]
        WA[nu + 1 + ns : nu + 1 + ns + nf] = sw[:nf]
        WA[-1] = self.out_lo @ W if n else 0.0
        self.WAT = np.ascontiguousarray(WA.T)
        # can the lean plan's sum overflow? Every y lies in [0, 1] (a points curve: between its values)
        ymax = np.ones(n + 1)
        for kind, a, b, _, pts in self.curve_runs:
            if kind == "points":
                ymax[a:b] = max(1.0, max(abs(v) for v in pts[1]))
        gmax = np.concatenate([ymax[nf:], np.ones(ns), ymax[:nf], [1.0]])
        with np.errstate(all="ignore"):
            bound = np.abs(WA).T @ gmax
        self.bounded = bool(np.isfinite(bound).all() and (bound < 1e300).all())
        self.in_lo1 = np.append(self.in_lo, 0.0)
        self.scale1 = np.append(self.scale, 1.0)
        self.RVb = np.zeros(n + 1)  # the raw values, copied from the list the events land in
        self.pack = struct.Struct(f"{n + 1}d").pack_into
        """``pack(RVb, 0, *raw)``: the list's floats into RVb exactly, a few times faster than ``RVb[:] = raw``."""
        self.RV = self.RVb[:n]
        self.RES = np.zeros(k)
        self.T = np.zeros(k)
        self.F = np.zeros(())  # the ball's factor, as an array (a Python float costs a numpy call more)
        self.Q = np.zeros(n)
        # the filter's speed (times its factor in the smoothing, tb * |span|), as the real part of one of two
        # complex buffers: the lean plan writes the new one into the other buffer in one complex product,
        # c2 * speed + c1 * tb * |span| * step, the step in the imaginary part
        self.Z = (np.zeros(nf, complex), np.zeros(nf, complex))
        self.zpar = 0
        self.WC = np.zeros(nf, complex)
        self.A = np.zeros(nf)
        self.C12 = np.zeros((2, nf))
        self.TN = np.zeros(nf)
        self.up = np.zeros(n)
        self.dn = np.zeros(n)
        self.steady = False
        self._observed: np.ndarray | None = None
        self._text, code = _numpy_source(self)
        self._code = code
        self.owner = self  # whose ``run`` the lean plan switches between its two halves

    def reset(self, held: list[float]) -> None:
        n = self.st.n
        self.level = np.zeros(n)
        self.X[:] = np.nan  # no sample yet
        self.Z[0][:] = 0.0
        self.Z[1][:] = 0.0
        self.zpar = 0
        self.picked = ~self.pickup
        self.held = np.array(held, np.float64)
        self.last_side = np.zeros(n)
        self.steady = False
        self._observed = None
        ns: dict = {
            "_clip": _CLIP, "_max": np.maximum, "_min": np.minimum, "_add": np.add, "_sub": np.subtract,
            "_mul": np.multiply, "_div": np.divide, "_pow": np.power, "_abs": np.abs, "_dot": np.dot,
            "_sqrt": math.sqrt, "_F32": _F32, "_interp": _interp, "_slow": self._slow, "_other": self._other,
            "_np": np,
        }  # fmt: skip
        exec(self._code, ns)
        self.leans = ns["_make"](self, self.st, self.owner)
        self.run: Callable = self._frame

    def set_dt(self, dt: float) -> None:
        chans = self.st.chans
        old = getattr(self, "_dt", None)
        if old is not None:  # the speeds are kept times tb * |span|, which scales with dt
            self.Z[self.zpar].real *= dt / old
        self._dt = dt
        for i in range(self.nf):
            c1, c2, tb, _tm, tn = dt_constants(chans[i].entry.smoothing, dt)
            tby = tb * abs(float(self.span[i]))
            self.C12[0, i], self.C12[1, i] = c1 * tby, c2
            self.WC[i] = complex(c2, -(c1 * tby))
            self.TN[i] = tn
        for c in range(self.st.n):
            if self.is_button[c]:
                self.up[c], self.dn[c] = _rates(chans[c].entry, dt)

    def observed(self) -> np.ndarray | None:
        return None if self.steady and self.plain else self._observed

    def fused_now(self) -> Callable | None:
        return None  # the writer, then the plan: one call more is nothing next to the plan's calls

    def source(self) -> str:
        return self._text

    # ---------------------------------------------------------------- frames
    def _frame(self, limits: Limits | None) -> np.ndarray:
        """A masked frame (and the lean plan from the next frame on, once steady)."""
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is caught and replaced below
            res = self._guard(self._general())
        if self.steady and self.plain:
            self.run = self.leans[self.zpar]
        return res if limits is None else self._clamp(res, limits.arr, limits.neg, limits.max_norm)

    @staticmethod
    def _clamp(res: np.ndarray, lims: np.ndarray, neg: np.ndarray, rmax: float) -> np.ndarray:
        """:meth:`FaceModel.clamp`, operation for operation, then float32."""
        out = np.minimum(np.maximum(res, neg), lims)
        n2 = float(out.dot(out))
        if n2 > rmax * rmax:
            out *= rmax / np.sqrt(n2)
        return out.astype(_F32)

    def _guard(self, res: np.ndarray) -> np.ndarray:
        n2 = float(res.dot(res))
        if n2 - n2 != 0.0:
            res = self._exact(self._last_contrib, self._last_active)
        return res

    def _contrib(self) -> np.ndarray:
        """Each channel's output in its own units (the lean plan keeps positions in the ranges)."""
        nf = self.nf
        y = np.concatenate([self.X, self.Y[nf:]]) if nf else self.Y.copy()
        with np.errstate(all="ignore"):
            return self.out_lo + self.span * y

    def _exact(self, contrib: np.ndarray, active: np.ndarray | None) -> np.ndarray:
        """A non-finite sum: recompute it from the channels that really move each component (a matrix product
        spreads one channel's infinity over every column as inf * 0), then replace what is still non-finite."""
        st = self.st
        with np.errstate(all="ignore"):
            if st.combine == "add":
                res = np.where(self.nonzero, contrib[:, None] * st.weights, 0.0).sum(axis=0)
            else:
                res = self._combine(contrib, active)
        return st._fix(res)

    def _slow(self, limits: Limits | None) -> np.ndarray:
        """The lean plan's sum was not finite."""
        res = self._exact(self._contrib(), None)
        return res if limits is None else self._clamp(res, limits.arr, limits.neg, limits.max_norm)

    def _other(self) -> np.ndarray:
        """The lean plan's combine for max and priority (which need each channel's output)."""
        return self._combine(self._contrib(), None)

    def _combine(self, contrib: np.ndarray, active: np.ndarray | None) -> np.ndarray:
        st = self.st
        if st.combine == "add":
            return contrib @ st.weights
        # max and priority decide ties by the mapping's own order
        inv = self.inverse
        c = contrib[inv]
        W = st.weights[inv]
        with np.errstate(all="ignore"):
            per = np.where(W != 0, c[:, None] * W, 0.0)
        k = st.k
        if st.combine == "max":
            idx = np.argmax(np.abs(per), axis=0)
            return per[idx, np.arange(k)]
        act = np.ones(st.n, bool) if active is None else active[inv]
        touched = np.array(st.touched, np.float64)[inv]
        rank = np.where(act, self.priority[inv] * 1e9 + touched, -np.inf)
        score = np.where(W != 0, rank[:, None], -np.inf)
        idx = np.argmax(score, axis=0)
        has = np.isfinite(score[idx, np.arange(k)])
        return np.where(has, per[idx, np.arange(k)], 0.0)

    def _curves(self) -> None:
        """Each curve run over its slice of y (the general frame; the lean plan has them written out)."""
        Y, Q = self.Y, self.Q
        for kind, a, b, ex, pts in self.curve_runs:
            u = Y[a:b]
            if kind == "expo":
                if ex == 2.0:
                    np.multiply(u, u, out=u)
                else:
                    np.power(u, ex, out=u)
            elif kind == "s-curve":
                q = Q[a:b]
                np.subtract(1.0, u, out=q)
                if ex == 2.0:
                    np.multiply(q, q, out=q)
                    np.multiply(u, u, out=u)
                    np.add(u, q, out=q)
                else:
                    np.power(q, ex, out=q)
                    np.power(u, ex, out=u)
                    np.add(u, q, out=q)
                    np.maximum(q, 1e-300, out=q)
                np.divide(u, q, out=u)
            else:
                xs, ys = pts
                for c in range(a, b):
                    Y[c] = _interp(float(Y[c]), xs, ys)

    def _general(self) -> np.ndarray:
        """Every stage, masked by which channels have a value: the start-up frames, and non-plain mappings."""
        st = self.st
        st._frame[0] += 1
        nf = self.nf
        self.pack(self.RVb, 0, *st.raw)
        raw = self.RV
        seen = raw == raw  # not NaN
        is_button = self.is_button
        Y = self.Y
        np.subtract(np.where(seen, raw, self.in_lo), self.in_lo, out=Y)
        np.multiply(Y, self.scale, out=Y)
        np.maximum(Y, 0.0, out=Y)
        np.minimum(Y, 1.0, out=Y)
        bip = self.bipolar
        s = np.where(bip, 2.0 * Y - 1.0, Y)
        s = np.where(self.invert, np.where(bip, -s, 1.0 - s), s)
        sign = np.sign(s)
        mag = np.where(bip, np.abs(s), s)
        if self.any_dz:
            mag = np.where(self.deadzone > 0, np.maximum(mag - self.deadzone, 0.0) * self.dz_gain, mag)
        Y[:] = mag
        self._curves()
        shaped = Y.copy()
        signed = np.where(bip, sign * shaped, shaped)
        if self.any_pair:  # x/y pairs limited to the unit circle
            has = self.pair >= 0
            partner = signed[np.maximum(self.pair, 0)]
            r = np.sqrt(signed * signed + partner * partner)
            big = has & bip & (r > 1.0)
            with np.errstate(divide="ignore", invalid="ignore"):
                signed = np.where(big, signed * (1.0 / r), signed)
        y = np.where(bip, 0.5 + 0.5 * signed, shaped)
        # buttons: a target level (pressed or latched) approached at the attack and release rates
        if self.nb:
            on = np.where(self.toggle, np.array(st.latched, bool), np.array(st.pressed, bool))
            level = np.where(on, np.minimum(self.level + self.up, 1.0), np.maximum(self.level - self.dn, 0.0))
            self.level = np.where(is_button, level, self.level)
            y = np.where(is_button, self.level, y)
            observed = seen | (is_button & (self.level > 0))
            seen = seen | is_button
        else:
            observed = seen
        # One Euro smoothing of the smoothed block, where seen (the first sample starts the filter)
        if nf:
            X, dx, yf = self.X, self.Z[self.zpar].real, y[:nf]
            upd = seen[:nf]
            xp = np.where(X == X, X, yf)
            step = yf - xp
            edx = self.C12[0] * step + self.C12[1] * dx
            filt = yf - step / (self.TN + np.abs(edx))
            X[:] = np.where(upd, filt, X)
            dx[:] = np.where(upd, edx, dx)
            y[:nf] = np.where(upd, filt, yf)
        out = self.out_lo + self.span * y
        ready = bool(seen.all())
        # soft takeover: a pick-up fader holds the current value until it crosses it
        if not self.picked.all():
            side = np.sign(out - self.held)
            crossed = seen & ((side == 0) | ((self.last_side != 0) & (side != self.last_side)))
            self.picked = self.picked | crossed
            self.last_side = np.where(seen, side, self.last_side)
            out = np.where(self.picked, out, self.held)
            seen = seen | ~self.picked
        contrib = np.where(seen, out, 0.0)
        self._observed = observed
        self._last_contrib, self._last_active = contrib, seen
        if ready and self.picked.all():
            self.steady = True
        return self._combine(contrib, seen)


POSITIONAL_OUT = ("_sub(", "_mul(", "_add(", "_div(", "_pow(", "_clip(", "_dot(", "_abs(")


def _numpy_source(p: _NumpyFrame) -> tuple[str, object]:
    """Source and code of the numpy path's lean plan, ``_make(frame, state) -> lean(limits)``: the steady
    frame of a plain mapping, one call a stage over views made once."""
    st = p.st
    n, nf, ns = st.n, p.nf, p.ns
    views: dict[str, str] = {
        "R": "st.raw", "FR": "st._frame", "RVb": "p.RVb", "Y1": "p.Y1", "LO": "p.in_lo1", "SC": "p.scale1",
        "X": "p.X", "Z0": "p.Z[0]", "Z1": "p.Z[1]", "Z0r": "p.Z[0].real", "Z1r": "p.Z[1].real",
        "Z0i": "p.Z[0].imag", "Z1i": "p.Z[1].imag", "WC": "p.WC", "A": "p.A", "TN": "p.TN",
        "GC": "p.GC", "WAT": "p.WAT", "RES": "p.RES", "T": "p.T", "F": "p.F", "rdot": "p.RES.dot",
        "tdot": "p.T.dot", "ZERO": "_np.array(0.0)", "ONE": "_np.array(1.0)", "TINY": "_np.array(1e-300)",
        "PACK": "p.pack",
    }  # fmt: skip
    body: list[str] = ["FR[0] += 1", "PACK(RVb, 0, *R)"]
    w = body.append
    src = "RVb"
    if bool((p.in_lo != 0).any()):
        w(f"_sub({src}, LO, out=Y1)")
        src = "Y1"
    if bool((p.scale != 1).any()):
        w(f"_mul({src}, SC, out=Y1)")
        src = "Y1"
    if _CLIP is not None:
        w(f"_clip({src}, ZERO, ONE, out=Y1)")
    else:
        w(f"_max({src}, ZERO, out=Y1)")
        w("_min(Y1, ONE, out=Y1)")
    for a, b in p.invert_runs:
        views[f"I{a}"] = f"p.Y[{a}:{b}]"
        w(f"_sub(ONE, I{a}, out=I{a})")
    runs = list(p.curve_runs)
    fused = None
    if ns:
        s0 = runs.pop()[1]
        a0 = s0
        if runs and runs[-1][0] == "expo" and runs[-1][3] == 2.0 and runs[-1][2] == s0:
            a0 = runs.pop()[1]  # the expo run just before squares in the same call
        fused = (s0, a0)
    for kind, a, b, ex, pts in runs:
        v = f"V{a}"
        views[v] = f"p.Y[{a}:{b}]"
        if kind == "expo":
            w(f"_mul({v}, {v}, out={v})" if ex == 2.0 else f"_pow({v}, {ex!r}, out={v})")
        elif kind == "s-curve":
            q = f"Q{a}"
            views[q] = f"p.Q[{a}:{b}]"
            w(f"_sub(ONE, {v}, out={q})")
            if ex == 2.0:
                w(f"_mul({q}, {q}, out={q})")
                w(f"_mul({v}, {v}, out={v})")
                w(f"_add({v}, {q}, out={q})")
            else:
                w(f"_pow({q}, {ex!r}, out={q})")
                w(f"_pow({v}, {ex!r}, out={v})")
                w(f"_add({v}, {q}, out={q})")
                w(f"_max({q}, TINY, out={q})")
            w(f"_div({v}, {q}, out={v})")
        else:
            w(f"for c in range({a}, {b}):")
            w(f"    Y1[c] = _interp(float(Y1[c]), {pts[0]!r}, {pts[1]!r})")
    if fused is not None:
        s0, a0 = fused
        views.update(Sv=f"p.Y[{s0}:{n}]", Ss=f"p.Yx[{n + 1}:{n + 1 + ns}]", Sq=f"p.Yx[{a0}:{n + 1 + ns}]")
        w("_sub(ONE, Sv, out=Ss)")
        w("_mul(Sq, Sq, out=Sq)")
        w("_add(Sv, Ss, out=Ss)")
        w("_div(Sv, Ss, out=Sv)")
    if nf:
        views["Yf"] = f"p.Y[:{nf}]"
        w("_sub(Yf, X, Zci)")  # the step
        w("_mul(Zc, WC, Zn)")  # the speed, c2 * speed + c1 * step, in the real part
        w("_abs(Znr, A)")
        w("_add(A, TN, A)")
        w("_div(Zci, A, A)")
        w("_sub(Yf, A, X)")  # the filtered value, 1 / (tn + v) of the step behind
        w("p.zpar = NEXT")
        w("owner.run = OTHER[0]")
    if st.combine == "add":
        w("_dot(WAT, GC, out=RES)")
        w("res = RES")
        if not p.bounded:
            w("n2 = float(rdot(RES))")
            w("if n2 - n2 != 0.0:")
            w("    return _slow(LIM)")
    else:
        w("res = _other()")
        w("n2 = float(res.dot(res))")
        w("if n2 - n2 != 0.0:")
        w("    return _slow(LIM)")
    w("if LIM is None:")
    w("    return res.copy()")
    w("rmax = LIM.max_norm")
    if _CLIP is not None:
        w("_clip(res, LIM.neg, LIM.arr, out=T)")
    else:
        w("_max(res, LIM.neg, out=T)")
        w("_min(T, LIM.arr, out=T)")
    w("n2 = float(tdot(T))")
    w("if n2 > rmax * rmax:")
    w("    F[...] = rmax / _sqrt(n2)")
    w("    _mul(T, F, out=T)")
    w("return T.astype(_F32)")
    # the output as a positional argument (a little cheaper than the keyword; not for maximum and minimum)
    body = [re.sub(r", out=", ", ", ln) if ln.startswith(POSITIONAL_OUT) else ln for ln in body]
    if not p.bounded:  # the sums may overflow (the guard catches it): no warnings for that
        body = ["with _np.errstate(over='ignore', invalid='ignore'):"] + ["    " + ln for ln in body]
    lines = ["def _make(p, st, owner):"]
    lines.extend(f"    {name} = {expr}" for name, expr in views.items())
    lines.append("    A_OTHER = [None]")
    lines.append("    B_OTHER = [None]")
    for v in (0, 1):  # two plans, alternating which complex buffer holds the speed
        sub = {"Zci": f"Z{v}i", "Zc": f"Z{v}", "Znr": f"Z{1 - v}r", "Zn": f"Z{1 - v}", "NEXT": str(1 - v),
               "OTHER": "A_OTHER" if v == 0 else "B_OTHER"}  # fmt: skip
        lines.append(f"    def lean{v}(LIM):")
        for line in body:
            for a, b in sub.items():
                line = re.sub(rf"\b{a}\b", b, line)
            lines.append("        " + line)
    lines.append("    A_OTHER[0] = lean1")
    lines.append("    B_OTHER[0] = lean0")
    lines.append("    return lean0, lean1")
    text = "\n".join(lines) + "\n"
    return text, compile(text, "<mapping plan>", "exec")


# ------------------------------------------------------------------------------------------------- hybrid


class _HybridFrame:
    """Large mappings: the generated scalar code while the state is not steady (channels without a value yet,
    pick-up faders waiting) or for good when the mapping is not plain (buttons, circles, bipolar inputs,
    deadzones), the numpy plan once a plain mapping is steady. The scalar code costs a fraction of a
    microsecond a channel whatever the state; the numpy plan's masked frame, which the start-up would need,
    costs more than a hundred. The handover converts the filter states (output units to positions in the
    range); from then on the numpy plan runs until the next reset."""

    def __init__(self, st: MappingState) -> None:
        self.st = st
        self.scalar = _ScalarFrame(st)
        self.numpy = _NumpyFrame(st)
        self.numpy.owner = self
        self.scalar.on_ready = self._ready
        self.scalar.want_fstable = st._fast_ok and not self.numpy.plain
        self.run: Callable = self.scalar.run
        self.on_numpy = False

    @property
    def steady(self) -> bool:
        return self.scalar.steady

    def reset(self, held: list[float]) -> None:
        self.numpy.reset(held)
        self.scalar.reset(held)
        self.on_numpy = False
        self.run = self.scalar.run

    def set_dt(self, dt: float) -> None:
        self.numpy.set_dt(dt)
        self.scalar.set_dt(dt)
        if not self.on_numpy:
            self.run = self.scalar.run

    def fused_now(self) -> Callable | None:
        return None if self.on_numpy else self.scalar.fused_now()

    def _ready(self) -> None:
        """The scalar state became steady: a plain mapping goes over to the numpy plan."""
        if not self.numpy.plain:
            self.run = self.scalar.run
            return
        sc, nu = self.scalar, self.numpy
        sc._state()
        span = nu.span
        for i, c in enumerate(sc.filt):  # the numpy plan keeps the smoothed channels first, in the same order
            s = float(span[c])
            nu.X[i] = (sc.X[i] - float(nu.out_lo[c])) / s if s != 0.0 else 0.0
            nu.Z[nu.zpar].real[i] = sc.D[i] if s > 0.0 else (-sc.D[i] if s < 0.0 else 0.0)
        nu.steady = True
        self.on_numpy = True
        self.run = nu.leans[nu.zpar]

    def observed(self) -> np.ndarray | None:
        return None if self.on_numpy else self.scalar.observed()

    def source(self) -> str:
        return self.scalar.source() + "\n" + self.numpy.source()
