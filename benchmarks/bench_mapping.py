"""Per-frame cost of the mapping layer and the engine, against a plain-Python reference in the same run.

Run from the repository root: ``python benchmarks/bench_mapping.py [--repeats N]``. For 8, 16, 64 and 256 mapped
controls (each with a curve and One Euro smoothing, as a real fader box), it times one frame of the engine: take
the frame's events (one per control), evaluate the mapping, clamp, hand out float32 coefficients. The reference is
the same transform written as naive per-control Python objects fed the same events, timed interleaved with the
engine so that both see the same load. The path column says how the mapping was compiled: generated scalar
Python whose steady frame runs compiled, "(C)", where the install built puppet/live/_frame.c; the "Python alone"
column times the same engine without it (scalar Python up to 32 channels; above, "hybrid": that code until the
state is steady, then the numpy plan), which gives the same values bit for bit. Targets:
8 controls at most 8 us, 64 at most 25 us, 256 at most 80 us, and faster than the naive reference at every size.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from rich.console import Console
from rich.table import Table

from devices.events import ControlEvent
from puppet.face.model import FaceModel
from puppet.live.engine import Engine
from puppet.live.mapping import parse_mapping

SIZES = (8, 16, 64, 256)
TARGETS_US = {8: 8.0, 64: 25.0, 256: 80.0}
"""Upper bounds on the engine frame's median, in microseconds (16 controls: only faster than naive)."""


def mapping_text(n: int, k: int) -> str:
    """A fader box of ``n`` controls on ``k`` components: linear, expo and s-curve in turn, all smoothed."""
    parts = ["version = 1"]
    curves = ["linear", "expo", "s-curve"]
    for i in range(n):
        parts.append(
            f'[[map]]\ncontrol = "c{i}"\ntarget = "pc{i % k + 1}"\noutput = [-3.0, 3.0]\n'
            f'curve = "{curves[i % 3]}"\nsmoothing = {{ min_cutoff = 1.0, beta = 0.3 }}\n'
        )
    return "\n".join(parts)


class NaiveChannel:
    """The reference: one Python object per control, as a first implementation would write it."""

    def __init__(self, curve: str, target: int) -> None:
        self.curve, self.target, self.value, self.x, self.dx = curve, target, 0.5, None, 0.0

    def frame(self, dt: float) -> float:
        u = min(max(self.value, 0.0), 1.0)
        if self.curve == "expo":
            u = u**2
        elif self.curve == "s-curve":
            u = u**2 / (u**2 + (1 - u) ** 2)
        y = -3.0 + 6.0 * u
        if self.x is None:
            self.x = y
        a_d = 1 / (1 + 1 / (2 * math.pi * 1.0 * dt))
        dx = (y - self.x) / dt
        self.dx += a_d * (dx - self.dx)
        cutoff = 1.0 + 0.3 * abs(self.dx)
        a = 1 / (1 + 1 / (2 * math.pi * cutoff * dt))
        self.x += a * (y - self.x)
        return self.x


class NaiveEngine:
    """The naive frame: each event sets its control's object, each object runs, the sum is clamped."""

    def __init__(self, n: int, k: int, model: FaceModel) -> None:
        curves = ["linear", "expo", "s-curve"]
        self.by_key = {("box", f"c{i}"): NaiveChannel(curves[i % 3], i % k) for i in range(n)}
        self.chans = list(self.by_key.values())
        self.k, self.model = k, model

    def step(self, events: list, dt: float) -> np.ndarray:
        for ev in events:
            ch = self.by_key.get((ev.device, ev.control))
            if ch is not None and math.isfinite(ev.value):
                ch.value = ev.value
        out = np.zeros(self.k)
        for ch in self.chans:
            out[ch.target] += ch.frame(dt)
        return self.model.clamp(out).astype(np.float32)


def interleaved_medians(fns: list, repeats: int, block: int = 20) -> list[float]:
    """Median microseconds per call of each function, timed in alternating blocks of ``block`` calls."""
    for fn in fns:
        for _ in range(200):
            fn()
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t = time.perf_counter()
            for _ in range(block):
                fn()
            times[i].append((time.perf_counter() - t) / block)
    return [float(np.median(ts) * 1e6) for ts in times]


def breakdown(model: FaceModel, k: int, repeats: int) -> Table:
    """Where an engine frame's time goes, on an engine of its own (the main table's figures are untouched): the
    mapping alone, the mapping with the clamp and the float32 copy, the whole frame; what is left is taking
    the frame's events and the frame's bookkeeping (the step's checks, the latency record, the calls). The
    compiled frame takes the events and runs in one call, so the two are not timed apart."""
    table = Table(title="where the frame's time goes (median us)")
    for col in ("controls", "evaluate", "+ clamp, float32", "engine frame", "the events and the rest"):
        table.add_column(col, justify="right")
    for n in SIZES:
        pool = [
            [ControlEvent("box", f"c{i}", 0.5 + 0.4 * math.sin(f / 60 + i), f / 60) for i in range(n)]
            for f in range(240)
        ]
        eng = Engine(model, parse_mapping(mapping_text(n, k)), rate=60)
        for f in range(3):
            eng.step(pool[f], f / 60)  # the routes learnt, the state steady
        st = eng.state
        lim = eng._limits  # the engine's own (the compiled clamp reads a Limits object's values once)
        frame = [0]

        def engine_frame(eng=eng, pool=pool, frame=frame):
            frame[0] += 1
            eng.step(pool[frame[0] % len(pool)], frame[0] / 60)

        val_us, cl_us, fr_us = interleaved_medians(
            [lambda st=st: st.values(1 / 60), lambda st=st, lim=lim: st.clamped(1 / 60, lim), engine_frame],
            repeats,
        )
        table.add_row(str(n), f"{val_us:.1f}", f"{cl_us:.1f}", f"{fr_us:.1f}", f"{fr_us - cl_us:.1f}")
    return table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=300, help="timed blocks of 20 frames per function")
    ap.add_argument(
        "--no-breakdown", dest="breakdown", action="store_false", help="leave out where the frame's time goes"
    )
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    k = 20
    X = rng.standard_normal((400, k)) @ rng.standard_normal((k, 117))
    model = FaceModel.fit(X, k=k)
    table = Table(title="one engine frame: take the frame's events, evaluate the mapping, clamp (median us)")
    cols = (
        "controls",
        "path",
        "evaluate",
        "engine frame",
        "Python alone",
        "naive Python",
        "naive / engine",
        "target",
    )
    for col in cols:
        table.add_column(col, justify="right")
    verdicts = []
    for n in SIZES:
        eng = Engine(model, parse_mapping(mapping_text(n, k)), rate=60)
        plain = Engine(model, parse_mapping(mapping_text(n, k)), rate=60, native=False)
        naive = NaiveEngine(n, k, model)
        # the events are made by the device threads, not the frame loop: build them beforehand
        pool = [
            [ControlEvent("box", f"c{i}", 0.5 + 0.4 * math.sin(f / 60 + i), f / 60) for i in range(n)]
            for f in range(240)
        ]
        frame = [0, 0, 0]

        def engine_frame(eng=eng, pool=pool, frame=frame):
            frame[0] += 1
            eng.step(pool[frame[0] % len(pool)], frame[0] / 60)

        def plain_frame(eng=plain, pool=pool, frame=frame):
            frame[2] += 1
            eng.step(pool[frame[2] % len(pool)], frame[2] / 60)

        def naive_frame(naive=naive, pool=pool, frame=frame):
            frame[1] += 1
            naive.step(pool[frame[1] % len(pool)], 1 / 60)

        st = eng.state
        e_us, p_us, n_us, ev_us = interleaved_medians(
            [engine_frame, plain_frame, naive_frame, lambda st=st: st.values(1 / 60)], args.repeats
        )
        target = TARGETS_US.get(n)
        ok = e_us < n_us and (target is None or e_us <= target)
        verdicts.append((n, e_us, n_us, target, ok))
        table.add_row(
            str(n), st.path + (" (C)" if st.native else ""), f"{ev_us:.1f}", f"{e_us:.1f}",
            f"{p_us:.1f} ({plain.state.path})", f"{n_us:.1f}", f"{n_us / e_us:.2f}",
            (f"<= {target:g}" if target else "< naive") + (" met" if ok else " NOT met"),
        )  # fmt: skip
    Console().print(table)
    print("evaluate: the mapping alone over every channel; engine frame: the frame's events (one per control),")
    print("the mapping, the clamp, float32; Python alone: the same engine without its compiled steady frame")
    print("(puppet/live/_frame.c), the same values bit for bit; naive: the transform as a Python object a control")
    for n, e_us, n_us, target, ok in verdicts:
        want = f"at most {target:g} us and faster than naive" if target else "faster than naive"
        print(f"{n:>4} controls: {e_us:.1f} us (naive {n_us:.1f} us), {want}: {'met' if ok else 'not met'}")
    if args.breakdown:
        Console().print(breakdown(model, k, max(args.repeats // 2, 1)))
        print("+ clamp, float32: the mapping and the clamp; the events and the rest: the engine frame less that")
        print("(taking the frame's events, the step's checks, the latency record, the calls)")


if __name__ == "__main__":
    main()
