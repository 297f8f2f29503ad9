"""What a live sender costs the frame loop: ``Sender.send()`` for one VMC destination at 60 Hz, against the
engine's own frame and an empty call measured in the same run.

Run from the repository root: ``python benchmarks/bench_send.py [--seconds 3]``. The default model (the real
performance on the realistic head) sends its capture at 60 Hz to a UDP receiver on loopback for ``--seconds``;
every ``send()`` is timed (it only queues the frame), and so is the sender thread's work per frame (rig weights,
the 52 ARKit weights, the VMC bundle, the datagram), which runs off the frame loop. For scale, the same bundle
built with python-osc's builders. The target is under 0.1 ms a frame for ``send()``.
"""

from __future__ import annotations

import argparse
import socket
import threading
import time

import numpy as np
from rich.console import Console
from rich.table import Table

from devices.events import ControlEvent
from puppet.export.send import Sender
from puppet.live.engine import Engine
from puppet.live.mapping import load_mapping
from puppet.live.stage import open_stage
from puppet.resources import mappings_dir


def timed_us(fn, repeats: int = 2000) -> tuple[float, float]:
    """Median and 99th percentile of ``fn()`` in microseconds, after a warm-up."""
    for _ in range(200):
        fn()
    times = np.empty(repeats)
    for i in range(repeats):
        t = time.perf_counter()
        fn()
        times[i] = time.perf_counter() - t
    return float(np.median(times) * 1e6), float(np.percentile(times, 99) * 1e6)


def python_osc_bundle(weights: np.ndarray, t: float, q: tuple) -> bytes:
    from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
    from pythonosc.osc_message_builder import OscMessageBuilder

    from puppet.capture.arkit import ARKIT_NAMES

    b = OscBundleBuilder(IMMEDIATELY)

    def add(address, *args):
        m = OscMessageBuilder(address)
        for a in args:
            m.add_arg(a)
        b.add_content(m.build())

    add("/VMC/Ext/OK", 1)
    add("/VMC/Ext/T", t)
    add("/VMC/Ext/Bone/Pos", "Head", 0.0, 0.0, 0.0, *q)
    for name, w in zip(ARKIT_NAMES, weights, strict=True):
        add("/VMC/Ext/Blend/Val", name, float(w))
    add("/VMC/Ext/Blend/Apply")
    return b.build().dgram


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="how long to send at 60 Hz (default 3)")
    args = ap.parse_args()
    stage = open_stage()
    model, scores, heads = stage.model, stage.scores, stage.head

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.2)
    received = [0]

    def drain() -> None:
        while True:
            try:
                rx.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            received[0] += 1

    threading.Thread(target=drain, daemon=True).start()

    # the reference: one engine frame of the shipped simulated fader box (its events made beforehand)
    engine = Engine(model, load_mapping(mappings_dir() / "sim_default.toml", k=model.k), rate=60)
    controls = [f"fader{i + 1}" for i in range(8)]
    pool = [[ControlEvent("sim", c, 0.5 + 0.4 * np.sin(f / 30 + i), f / 60) for i, c in enumerate(controls)]
            for f in range(240)]  # fmt: skip
    n = [0]

    def engine_frame() -> None:
        n[0] += 1
        engine.step(pool[n[0] % len(pool)], n[0] / 60)

    empty_us = timed_us(lambda: None)
    engine_us = timed_us(engine_frame)

    sender = Sender(f"vmc://127.0.0.1:{rx.getsockname()[1]}", model)
    frames = int(args.seconds * 60)
    send_times = np.empty(frames)
    start = time.perf_counter()
    for i in range(frames):
        j = i % len(scores)
        t0 = time.perf_counter()
        sender.send(i / 60, scores[j], heads[j] if heads is not None else None)
        send_times[i] = time.perf_counter() - t0
        wait = start + (i + 1) / 60 - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
    sender.close()
    time.sleep(0.3)
    got = received[0]
    send_us = (float(np.median(send_times) * 1e6), float(np.percentile(send_times, 99) * 1e6))

    dest = sender.destination
    dest.open()
    k = [0]

    def worker_frame() -> None:
        k[0] += 1
        j = k[0] % len(scores)
        dest.send(k[0] / 60, scores[j].astype(np.float64), tuple(heads[j]) if heads is not None else None)

    worker_us = timed_us(worker_frame, 1000)
    dest.close()
    from puppet.export.send import arkit_matrix
    from puppet.export.vmc import head_quaternion

    w = model.rig_weights(scores[0].astype(np.float64)) @ arkit_matrix(model)
    q = head_quaternion(*heads[0]) if heads is not None else (0.0, 0.0, 0.0, 1.0)
    pyosc_us = timed_us(lambda: python_osc_bundle(w, 0.0, q), 300)
    rx.close()

    table = Table(title=f"per frame, one VMC destination on loopback ({frames} frames at 60 Hz for send())")
    for col in ("what", "median us", "p99 us", "/ engine frame"):
        table.add_column(col, justify="right")
    rows = [
        ("empty Python call", empty_us),
        ("engine frame (reference)", engine_us),
        ("Sender.send() in the frame loop", send_us),
        ("sender thread: build + send a frame", worker_us),
        ("the same bundle built by python-osc", pyosc_us),
    ]
    for name, (med, p99) in rows:
        table.add_row(name, f"{med:.1f}", f"{p99:.1f}", f"{med / engine_us[0]:.2f}")
    Console().print(table)
    print(f"frames sent {sender.sent}, dropped {sender.dropped}, failed {sender.failed}; received {got}")
    met = send_us[0] < 100.0
    print(f"target: send() under 0.1 ms a frame: {'met' if met else 'not met'} ({send_us[0]:.1f} us median, "
          f"{send_us[1]:.1f} us p99)")  # fmt: skip


if __name__ == "__main__":
    main()
