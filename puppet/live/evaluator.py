"""The mapping at run time: the pure per-frame transform from control values to coefficients.

:mod:`puppet.live.mapping` is the file format (validated, frozen); this module is what runs every frame: curves,
deadzones, soft takeover, One Euro smoothing, buttons with attack and release, relative encoders, combining.
"""

from __future__ import annotations

import numpy as np

from puppet.live.mapping import COMPONENT, CURVES, Entry, Mapping, OneEuro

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
