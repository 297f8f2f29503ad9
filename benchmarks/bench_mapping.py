"""Per-frame cost of the mapping layer and the engine, against a plain-Python reference in the same run.

Run from the repository root: ``python benchmarks/bench_mapping.py``. For 8, 16, 64 and 256 mapped controls (each
with a curve and One Euro smoothing, as a real fader box), it times one frame of the engine: feed the frame's
events, evaluate, clamp. The reference is the same transform written as naive per-control Python objects, so the
ratio says what the vectorised evaluation buys. The target is under 50 microseconds a frame for 64 controls.
"""

from __future__ import annotations

import math
import time

import numpy as np
from rich.console import Console
from rich.table import Table

from devices.events import ControlEvent
from puppet.face.model import FaceModel
from puppet.live.engine import Engine
from puppet.live.mapping import parse_mapping


def mapping_text(n: int, k: int) -> str:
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

    def __init__(self, curve: str) -> None:
        self.curve, self.value, self.x, self.dx = curve, 0.5, None, 0.0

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


def median_us(fn, repeats: int = 2000) -> float:
    for _ in range(200):
        fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times) * 1e6)


def main() -> None:
    rng = np.random.default_rng(0)
    k = 20
    X = rng.standard_normal((400, k)) @ rng.standard_normal((k, 117))
    model = FaceModel.fit(X, k=k)
    table = Table(title="one engine frame: feed the frame's events, evaluate the mapping, clamp (median)")
    for col in ("controls", "evaluate us", "engine frame us", "naive Python us", "naive / engine"):
        table.add_column(col, justify="right")
    result64 = None
    for n in (8, 16, 64, 256):
        eng = Engine(model, parse_mapping(mapping_text(n, k)), rate=60)
        frame = [0]
        # the events are made by the device threads, not the frame loop: build them beforehand
        pool = [
            [ControlEvent("box", f"c{i}", 0.5 + 0.4 * math.sin(f / 60 + i), f / 60) for i in range(n)]
            for f in range(240)
        ]

        def engine_frame(eng=eng, pool=pool, frame=frame):
            frame[0] += 1
            eng.step(pool[frame[0] % len(pool)], frame[0] / 60)

        chans = [NaiveChannel(["linear", "expo", "s-curve"][i % 3]) for i in range(n)]
        out = np.zeros(k)

        def naive_frame(chans=chans, frame=frame, out=out):
            frame[0] += 1
            t = frame[0] / 60
            out[:] = 0
            for i, ch in enumerate(chans):
                ch.value = 0.5 + 0.4 * math.sin(t + i)
                out[i % k] += ch.frame(1 / 60)
            model.clamp(out)

        e_us, n_us = median_us(engine_frame), median_us(naive_frame)
        st = eng.state
        ev_us = median_us(lambda st=st: st.evaluate(1 / 60))
        if n == 64:
            result64 = e_us
        table.add_row(str(n), f"{ev_us:.1f}", f"{e_us:.1f}", f"{n_us:.1f}", f"{n_us / e_us:.2f}")
    Console().print(table)
    print("evaluate: the mapping alone over every channel; engine frame: taking the frame's events")
    print("(one per control), the mapping, the clamp; naive: the same transform as one Python object per control")
    print(
        f"target: under 50 us a frame for 64 controls: {'met' if result64 < 50 else 'not met'} ({result64:.1f} us)"
    )


if __name__ == "__main__":
    main()
