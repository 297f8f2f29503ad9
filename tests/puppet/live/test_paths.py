"""The mapping's two compiled paths, generated scalar Python and the numpy plan: they agree with each other and
with the reference implementation to rounding on random mappings that use every feature, over random event
streams; each is deterministic; and a non-finite control value never reaches the coefficients."""

import math

import numpy as np
import pytest

from devices.events import STATUS, ControlEvent
from puppet.face.model import FaceModel, clamp_list
from puppet.live.engine import Engine
from puppet.live.evaluator import NATIVE, SCALAR_MAX_CHANNELS, MappingState
from puppet.live.mapping import COMPONENT, CURVES, Entry, Mapping, OneEuro, parse_mapping

DT = 1 / 60
K = 8

# ------------------------------------------------------------------------------------------------- reference

_LINEAR, _EXPO, _SCURVE, _POINTS = range(4)


class ReferenceState:
    """The mapping's frame as it was before the scalar and numpy paths, kept verbatim: the reference semantics,
    which both paths must give to rounding."""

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
        else:  # (the one change: a control driving several channels takes its place in the order, not the end)
            idx, vals = [], []
            for key, r, v in zip(latest, routes, values, strict=True):
                if type(r) is tuple:
                    cont, buttons = r
                    idx.extend(cont)
                    vals.extend([v] * len(cont))
                    if buttons:
                        self.feed(key[0], key[1], v)
                elif r >= 0:
                    idx.append(r)
                    vals.append(v)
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


# ------------------------------------------------------------------------------------------------- random mappings

POSES = "[poses]\nsmile = { pc2 = -1.5, pc4 = 0.8 }\nwide = { pc1 = 0.5, pc3 = 1.25, pc5 = -0.75 }\n"
DEVICES = ("padA", "padB", "other")


def _range(rng, bipolar: bool) -> tuple[float, float]:
    if bipolar:
        lo, hi = -float(rng.uniform(0.5, 2.0)), float(rng.uniform(0.5, 2.0))
    else:
        lo = float(rng.choice([0.0, 0.0, rng.uniform(-3, 3)]))
        hi = lo + float(rng.choice([1.0, rng.uniform(0.2, 4.0)]))
    return (hi, lo) if rng.uniform() < 0.15 else (lo, hi)  # some reversed


def shaping_lines(rng) -> list[str]:
    """A random entry's output range, curve (or points), invert and deadzone lines."""
    e: list[str] = []
    olo = float(rng.uniform(-4, 1))
    e.append(f"output = [{olo!r}, {olo + float(rng.choice([-1, 1])) * float(rng.uniform(0.5, 5))!r}]")
    curve = str(rng.choice(CURVES))
    if curve == "points":
        xs = np.sort(rng.choice(np.linspace(0, 1, 11), size=int(rng.integers(2, 5)), replace=False))
        e.append("points = [" + ", ".join(f"[{float(x)!r}, {float(rng.uniform(-1, 2))!r}]" for x in xs) + "]")
    else:
        e.append(f'curve = "{curve}"')
        if curve != "linear" and rng.uniform() < 0.5:
            e.append(f"expo = {float(rng.choice([0.5, 1.7, 3.0]))!r}")
    if rng.uniform() < 0.2:
        e.append("invert = true")
    if rng.uniform() < 0.3:
        e.append(f"deadzone = {float(rng.uniform(0.02, 0.3))!r}")
    return e


def random_mapping(seed: int, n: int, combine: str | None = None) -> tuple[str, list[tuple[str, str, tuple]]]:
    """A mapping of ``n`` entries drawing on every feature, and its controls: (kind, name, input range)."""
    rng = np.random.default_rng(seed)
    combine = combine or str(rng.choice(["add", "add", "max", "priority"]))
    parts = ["version = 1", f'combine = "{combine}"', POSES]
    controls = []
    for i in range(n):
        kind = str(rng.choice(["fader", "fader", "axis", "stick", "button", "encoder"]))
        target = f"pc{rng.integers(1, K + 1)}" if rng.uniform() < 0.8 else f"pose:{rng.choice(['smile', 'wide'])}"
        e = ["[[map]]"]
        name = f"c{i}" if rng.uniform() < 0.85 or not controls else controls[rng.integers(len(controls))][1]
        if kind == "stick":
            lo, hi = _range(rng, True)
            e += [f'controls = ["x{i}", "y{i}"]', f'targets = ["pc{rng.integers(1, K + 1)}", "{target}"]']
            e.append(f"input = [{lo!r}, {hi!r}]")
            if rng.uniform() < 0.7:
                e.append("circle = true")
            controls += [("axis", f"x{i}", (lo, hi)), ("axis", f"y{i}", (lo, hi))]
        else:
            e += [f'control = "{name}"', f'target = "{target}"']
            lo, hi = _range(rng, kind == "axis")
            e.append(f"input = [{lo!r}, {hi!r}]")
            if kind == "button":
                e.append(f'button = "{rng.choice(["momentary", "toggle"])}"')
                e.append(f"attack = {float(rng.choice([0.0, rng.uniform(0.01, 0.3)]))!r}")
                e.append(f"release = {float(rng.choice([0.0, rng.uniform(0.01, 0.3)]))!r}")
            if kind == "encoder":
                e.append(f"step = {float(rng.uniform(0.01, 0.2))!r}")
            controls.append((kind, name, (lo, hi)))
        e += shaping_lines(rng)
        if rng.uniform() < 0.6:
            mc, beta, dc = rng.uniform(0.5, 3.0), rng.choice([0.0, rng.uniform(0.01, 1.0)]), rng.uniform(0.5, 2.0)
            mc, beta, dc = float(mc), float(beta), float(dc)
            e.append(f"smoothing = {{ min_cutoff = {mc!r}, beta = {beta!r}, d_cutoff = {dc!r} }}")
        if rng.uniform() < 0.25:
            e.append('takeover = "pickup"')
        if rng.uniform() < 0.5:
            e.append(f"priority = {int(rng.integers(0, 3))}")
        if rng.uniform() < 0.15:
            e.append(f'device = "{rng.choice(DEVICES[:2])}"')
        parts.append("\n".join(e))
    return "\n\n".join(parts) + "\n", controls


def random_events(seed: int, controls, frames: int = 240) -> list[ControlEvent]:
    """Events over ``frames`` frames: values a little past each input range, every edge of the buttons,
    encoder steps, from three devices."""
    rng = np.random.default_rng(seed)
    out = []
    for f in range(frames):
        for kind, name, (lo, hi) in controls:
            if rng.uniform() > 0.35:
                continue
            dev = str(rng.choice(DEVICES))
            t = (f + rng.uniform()) * DT
            if kind == "button":
                for _ in range(int(rng.integers(1, 3))):
                    out.append(ControlEvent(dev, name, float(rng.integers(0, 2)), t, "button"))
            elif kind == "encoder":
                out.append(ControlEvent(dev, name, float(rng.choice([-3, -1, 1, 2])), t, "relative"))
            else:
                for _ in range(int(rng.integers(1, 3))):
                    v = lo + (hi - lo) * float(rng.uniform(-0.1, 1.1))
                    out.append(ControlEvent(dev, name, v, t))
    out.sort(key=lambda e: e.t)
    return out


def frames_of(events: list[ControlEvent], frames: int) -> list[list[ControlEvent]]:
    """The events each frame takes (frame i: stamped before (i + 1) / 60)."""
    out: list[list[ControlEvent]] = [[] for _ in range(frames)]
    for ev in events:
        out[min(int(ev.t / DT), frames - 1)].append(ev)
    return out


def feed_frame(state, events) -> None:
    """What the engine does with one frame's events: every non-continuous event in order, then the latest value
    of each continuous control, in the order of those last values (a channel that two devices drive takes the
    value sent last)."""
    latest = {}
    for ev in events:
        if ev.kind == "continuous":
            latest.pop((ev.device, ev.control), None)
            latest[(ev.device, ev.control)] = ev.value
    for ev in events:
        if ev.kind != "continuous" and ev.control != STATUS:
            state.feed(ev.device, ev.control, ev.value, ev.kind)
    if latest:
        state.feed_latest(latest)


def run_states(text: str, events, frames: int, current=None):
    """Each implementation's (frames, K) values for one mapping and event stream."""
    m = parse_mapping(text, "random.toml", K)
    states = {
        "reference": ReferenceState(m, K),
        "scalar": MappingState(m, K, path="scalar"),
        "numpy": MappingState(m, K, path="numpy"),
        "hybrid": MappingState(m, K, path="hybrid"),
    }
    out = {name: np.zeros((frames, K)) for name in states}
    for st in states.values():
        st.reset(current)
    for f, batch in enumerate(frames_of(events, frames)):
        for name, st in states.items():
            feed_frame(st, batch)
            out[name][f] = st.evaluate(DT)
    return out, states


@pytest.mark.parametrize("seed", range(24))
def test_scalar_and_numpy_paths_agree_with_the_reference_on_random_mappings(seed):
    rng = np.random.default_rng(1000 + seed)
    n = int(rng.integers(3, 14)) if seed % 3 else int(rng.integers(20, 45))
    text, controls = random_mapping(seed, n, combine=["add", "max", "priority"][seed % 3])
    events = random_events(seed, controls)
    current = rng.uniform(-2, 2, K) if seed % 2 else None
    out, states = run_states(text, events, 240, current)
    for name in ("scalar", "numpy", "hybrid"):
        assert np.isfinite(out[name]).all()
        np.testing.assert_allclose(out[name], out["reference"], rtol=1e-9, atol=1e-9, err_msg=name)
    np.testing.assert_allclose(out["scalar"], out["numpy"], rtol=1e-9, atol=1e-9)
    assert np.abs(out["reference"]).max() > 0  # it did move
    np.testing.assert_array_equal(states["scalar"].active, states["numpy"].active)
    np.testing.assert_array_equal(states["scalar"].active, states["hybrid"].active)


def test_the_random_mappings_use_every_feature():
    texts = [random_mapping(seed, 30)[0] for seed in range(24)]
    entries = [e for text in texts for e in parse_mapping(text, "random.toml", K).entries]
    assert {e.curve for e in entries} == set(CURVES)
    assert any(e.bipolar for e in entries) and any(e.invert for e in entries)
    assert any(e.deadzone > 0 for e in entries) and any(e.circle for e in entries)
    assert {e.button for e in entries} == {None, "momentary", "toggle"}
    assert any(e.attack > 0 for e in entries) and any(e.release > 0 for e in entries)
    assert any(e.takeover == "pickup" for e in entries) and any(e.smoothing is not None for e in entries)
    assert any(e.device for e in entries) and any(t.startswith("pose:") for e in entries for t in e.targets)
    assert any(e.input[0] > e.input[1] for e in entries) and any(e.expo != 2.0 for e in entries)
    kinds = {ev.kind for seed in range(4) for ev in random_events(seed, random_mapping(seed, 30)[1], 20)}
    assert kinds == {"continuous", "button", "relative"}


@pytest.mark.parametrize("which", ["random", "faders"])
def test_a_changing_frame_period_keeps_the_paths_on_the_reference(which):
    """evaluate(dt) with a different period now and then (the engine's never changes; the filters must still
    follow): the scalar path compiles anew, the numpy one rescales, both keep to the reference."""
    if which == "random":
        text, controls = random_mapping(11, 36, "add")
    else:
        text, controls = fader_box(40), [("fader", f"c{i}", (0.0, 1.0)) for i in range(40)]
    events = random_events(11, controls, 90)
    m = parse_mapping(text, "random.toml", K)
    states = [ReferenceState(m, K), MappingState(m, K, path="scalar"), MappingState(m, K, path="numpy")]
    rng = np.random.default_rng(5)
    for batch in frames_of(events, 90):
        dt = float(rng.choice([DT, DT, 1 / 30, 1 / 144]))
        vals = []
        for st in states:
            feed_frame(st, batch)
            vals.append(st.evaluate(dt))
        np.testing.assert_allclose(vals[1], vals[0], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(vals[2], vals[0], rtol=1e-9, atol=1e-9)
    if which == "faders":
        assert states[2].steady and states[2]._impl.run in states[2]._impl.leans  # the lean plan ran


@pytest.mark.parametrize("path", ["scalar", "numpy", "hybrid"])
def test_each_path_is_deterministic(path):
    text, controls = random_mapping(7, 30, "add")
    events = random_events(7, controls)
    runs = []
    for _ in range(2):
        st = MappingState(parse_mapping(text, "random.toml", K), K, path=path)
        vals = []
        for batch in frames_of(events, 240):
            feed_frame(st, batch)
            vals.append(st.evaluate(DT))
        runs.append(np.array(vals))
    assert runs[0].tobytes() == runs[1].tobytes()


def fader_box(n: int, k: int = K) -> str:
    curves = ["linear", "expo", "s-curve"]
    return "version = 1\n" + "".join(
        f'[[map]]\ncontrol = "c{i}"\ntarget = "pc{i % k + 1}"\ncurve = "{curves[i % 3]}"\n'
        "smoothing = { min_cutoff = 1.0, beta = 0.3 }\n"
        for i in range(n)
    )


@pytest.mark.parametrize("n", [8, 64])
def test_a_steady_fader_box_takes_the_lean_frame_and_agrees(n):
    """All controls sending every frame: after the first frame both paths run their steady code (the numpy
    plan, the scalar stable function) and still agree with the reference."""
    rng = np.random.default_rng(n)
    m = parse_mapping(fader_box(n))
    states = [ReferenceState(m, K)] + [MappingState(m, K, path=p) for p in ("scalar", "numpy", "hybrid")]
    for f in range(120):
        latest = {("box", f"c{i}"): float(rng.uniform(-0.1, 1.1)) for i in range(n if f else n // 2)}
        vals = []
        for st in states:
            st.feed_latest(latest)
            vals.append(st.evaluate(DT))
        for v in vals[1:]:
            np.testing.assert_allclose(v, vals[0], rtol=1e-9, atol=1e-9)
    assert all(st.steady for st in states[1:])
    assert "def stable" in states[1].source() and "def lean0" in states[2].source()
    assert states[3]._impl.on_numpy  # the hybrid handed over to the numpy plan


def test_the_path_follows_the_size_of_the_mapping():
    small = MappingState(parse_mapping(fader_box(SCALAR_MAX_CHANNELS)), K, native=False)
    large = MappingState(parse_mapping(fader_box(SCALAR_MAX_CHANNELS + 1)), K, native=False)
    assert small.path == "scalar" and large.path == "hybrid"
    assert not small.native and not large.native
    if NATIVE:  # the compiled steady frame costs little a channel at any size: the scalar path throughout
        large = MappingState(parse_mapping(fader_box(SCALAR_MAX_CHANNELS + 1)), K)
        assert large.path == "scalar" and large.native
        priority = fader_box(SCALAR_MAX_CHANNELS + 1).replace("version = 1", 'version = 1\ncombine = "priority"')
        assert MappingState(parse_mapping(priority), K).path == "hybrid"  # not for the compiled frame
    with pytest.raises(ValueError, match="path"):
        MappingState(parse_mapping(fader_box(2)), K, path="gpu")


def test_clamp_list_is_the_models_clamp():
    rng = np.random.default_rng(3)
    model = FaceModel(np.zeros(30), np.eye(K, 30), np.ones(K), np.ones(K) / K)
    model.set_limits(rng.uniform(0.5, 3.0, K), max_norm=4.0)
    for scale in (0.3, 1.0, 5.0):
        for _ in range(200):
            c = rng.standard_normal(K) * scale
            np.testing.assert_allclose(model.clamp_values(c.tolist()), model.clamp(c), rtol=1e-15, atol=1e-15)
            np.testing.assert_array_equal(
                np.array(clamp_list(c.tolist(), model.limits.tolist(), model.max_norm), np.float32),
                model.clamp(c).astype(np.float32),
            )


# ------------------------------------------------------------------------------------------------- the engine


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((300, K)) * np.linspace(5, 1, K) @ rng.standard_normal((K, 40))
    return FaceModel.fit(X, k=K)


@pytest.mark.parametrize("seed", range(6))
def test_engine_replays_agree_between_paths(model, seed):
    text, controls = random_mapping(seed, 12 if seed % 2 else 36)
    events = random_events(seed, controls)
    a = Engine(model, parse_mapping(text, "random.toml", K), path="scalar").replay(events, t0=0.0, seconds=4.0)
    assert a.dtype == np.float32 and np.isfinite(a).all()
    for path in ("numpy", "hybrid"):
        b = Engine(model, parse_mapping(text, "random.toml", K), path=path).replay(events, t0=0.0, seconds=4.0)
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)
    assert np.abs(a).max() > 0


@pytest.mark.parametrize("seed", range(6))
def test_engine_frames_follow_the_reference(model, seed):
    """The whole frame (the events' fast way in and the general one, the compiled path) against the reference
    fed the same frames, unclamped."""
    text, controls = random_mapping(200 + seed, 10 if seed % 2 else 40)
    events = random_events(seed, controls)
    m = parse_mapping(text, "random.toml", K)
    ref = ReferenceState(m, K)
    want = []
    for batch in frames_of(events, 240):
        feed_frame(ref, batch)
        want.append(ref.evaluate(DT))
    got = Engine(model, m, clamp=False).replay(events, t0=0.0, seconds=4.0)
    np.testing.assert_allclose(got, np.array(want, np.float32), rtol=1e-6, atol=1e-6)


def with_nonfinite(events: list[ControlEvent], seed: int) -> tuple[list[ControlEvent], int]:
    """The events with NaN and +-inf values slipped in among them (every kind), and how many."""
    rng = np.random.default_rng(seed)
    bad = []
    for ev in events[::7]:
        v = float(rng.choice([math.nan, math.inf, -math.inf]))
        bad.append(ControlEvent(ev.device, ev.control, v, ev.t, ev.kind))
    bad.append(ControlEvent("padA", STATUS, math.nan, events[3].t, "status"))
    bad.append(ControlEvent("padA", "unmapped", math.inf, events[5].t))
    return sorted(events + bad, key=lambda e: e.t), len(bad)


@pytest.mark.parametrize("path", ["scalar", "numpy", "hybrid"])
@pytest.mark.parametrize("seed", range(3))
def test_nonfinite_values_are_dropped_as_if_never_sent(model, path, seed):
    text, controls = random_mapping(50 + seed, 10 if path == "scalar" else 40)
    clean = random_events(seed, controls)
    dirty, count = with_nonfinite(clean, seed)
    eng = Engine(model, parse_mapping(text, "random.toml", K), path=path)
    got = eng.replay(dirty, t0=0.0, seconds=4.0)
    want = Engine(model, parse_mapping(text, "random.toml", K), path=path).replay(clean, t0=0.0, seconds=4.0)
    assert np.isfinite(got).all()
    assert got.tobytes() == want.tobytes()
    assert sum(eng.stats.nonfinite.values()) == count
    by_device = {}
    for ev in dirty:
        if not math.isfinite(ev.value):
            by_device[ev.device] = by_device.get(ev.device, 0) + 1
    assert eng.stats.nonfinite == by_device
    assert eng.stats.summary()["nonfinite_events"] == count
    assert eng.stats.nonfinite_coefficients == 0 and "nonfinite_coefficients" not in eng.stats.summary()


@pytest.mark.parametrize("path", ["scalar", "numpy", "hybrid"])
def test_a_fader_box_drops_nonfinite_values_on_its_fast_way_in(model, path):
    """All controls every frame (the fast way in), one of them NaN or infinite now and then."""
    n = 8 if path == "scalar" else 48
    clean, dirty = [], []
    rng = np.random.default_rng(1)
    for f in range(120):
        for i in range(n):
            ev = ControlEvent("box", f"c{i}", float(rng.uniform()), f * DT)
            clean.append(ev)
            dirty.append(ev)
        if f % 10 == 3:
            dirty.append(ControlEvent("box", f"c{f % n}", [math.nan, math.inf, -math.inf][f % 3], f * DT))
    m = parse_mapping(fader_box(n))
    eng = Engine(model, m, path=path)
    got = eng.replay(dirty, t0=-DT)
    want = Engine(model, m, path=path).replay(clean, t0=-DT)
    assert np.isfinite(got).all() and got.tobytes() == want.tobytes()
    assert eng.stats.nonfinite == {"box": 12}
    assert eng.state.steady


@pytest.mark.parametrize("path", ["scalar", "numpy", "hybrid"])
def test_a_mapping_that_overflows_gives_the_base_instead(model, path):
    """Extreme but finite settings (a points curve up to 1e305 on an output range of a million) overflow: those
    coefficients come out as the base value and are counted; the others are untouched."""
    extra = "".join(
        f'[[map]]\ncontrol = "f{i}"\ntarget = "pc{i % 4 + 2}"\n' for i in range(3 if path == "scalar" else 40)
    )
    big = 'control = "big"\ntarget = "pc1"\noutput = [0.0, 1e6]\npoints = [[0.0, 0.0], [1.0, 1e305]]\n'
    text = "version = 1\n[[map]]\n" + big + extra
    m = parse_mapping(text)
    eng = Engine(model, m, path=path)
    eng.base = np.full(K, 0.25)
    ref = Engine(model, m, path=path)
    ref.base = np.full(K, 0.25)
    evs = [ControlEvent("box", "big", 0.9, 0.001)] + [ControlEvent("box", f"f{i}", 0.7, 0.001) for i in range(3)]
    for step in range(5):
        c = eng.step(evs, (step + 1) * DT)
        assert np.isfinite(c).all()
        assert c[0] == np.float32(0.25)  # the base, where the mapping overflowed
        d = ref.step(evs[1:], (step + 1) * DT)
        assert c[1:].tobytes() == d[1:].tobytes()
    assert eng.stats.nonfinite_coefficients == 5 == eng.state.nonfinite_out
    assert eng.stats.summary()["nonfinite_coefficients"] == 5
    with pytest.raises(ValueError):
        eng.base[0] = 1.0  # read-only: assign a new vector instead


def test_the_last_event_of_each_device_is_kept_for_the_status_line(model):
    eng = Engine(model, parse_mapping(fader_box(4)))
    eng.step([ControlEvent("a", "c0", 0.1, 0.0), ControlEvent("b", "c1", 0.2, 0.0)], DT)
    eng.step([ControlEvent("a", "c2", 0.3, DT), ControlEvent("a", "c3", math.nan, DT)], 2 * DT)
    eng.step([ControlEvent("b", STATUS, 1.0, 2 * DT, "status")], 3 * DT)
    assert eng.last_values == {("a", "c2"): 0.3, ("b", "c1"): 0.2}
    assert eng.status == {"b": 1.0}


def test_unclamped_and_clamped_engines(model):
    m = parse_mapping('version = 1\n[[map]]\ncontrol = "f"\ntarget = "pc1"\noutput = [-9.0, 9.0]\n')
    on, off = Engine(model, m), Engine(model, m, clamp=False)
    ev = [ControlEvent("box", "f", 1.0, 0.0)]
    assert on.step(ev, DT)[0] == np.float32(model.limits[0]) and off.step(ev, DT)[0] == np.float32(9.0)
    on.clamp = False
    assert on.step([], 2 * DT)[0] == np.float32(9.0)


@pytest.mark.parametrize("path", ["scalar", "numpy", "hybrid"])
def test_a_control_two_devices_send_in_one_frame_takes_the_value_sent_last(model, path):
    """Whichever way the frame goes in (the fast way, or the general one a button edge forces), a channel two
    devices drive in the same frame takes the value sent last."""
    n = 4 if path == "scalar" else 40
    m = parse_mapping(
        fader_box(n).replace('curve = "expo"', 'curve = "linear"').replace("smoothing", "# smoothing")
    )
    plain = [
        ControlEvent("a", "c0", 0.2, 0.0),
        ControlEvent("b", "c0", 0.7, 0.0),
        ControlEvent("a", "c0", 0.9, 0.0),
    ]
    button = [ControlEvent("a", "b0", 1.0, 0.0, "button")]
    for extra in ([], button):
        eng = Engine(model, m, clamp=False, path=path)
        c = eng.step(plain + extra, DT)
        assert c[0] == np.float32(-3.0 + 6.0 * 0.9)
