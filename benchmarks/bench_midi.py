"""MIDI CC-to-event latency through JACK: from the moment a sender hands a CC to JACK to the moment facepuppet's
MIDI driver stamps the event (and to when the frame loop could drain it), on one monotonic clock.

Run from the repository root with ``python benchmarks/bench_midi.py`` (``--count N``, ``--gap S``). It uses the
running JACK server (``JACK_DEFAULT_SERVER`` or the default one) or, when none runs, starts its own
``jackd -r -d dummy -r 48000 -p 64``, counts the xruns it reports, and stops it at the end. The target: a
median and p99 within one frame period at 60 Hz plus one JACK period. ``--busy`` runs a CPU-bound Python thread
beside the driver, as a frame loop would. No Python runs in JACK's process thread (rtmidi queues; the driver's
MIDI process, devices.midi_host, drains and stamps each message with its arrival; the driver's reader thread
parses what comes through the pipe), so a busy interpreter delays when the loop gets the events (the drained
row), not their stamps; messages lost are then JACK's own xruns (on a loaded machine
without realtime scheduling). Before, the driver's callback ran in JACK's thread and waited there for the GIL.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

try:
    import devices
except ImportError:  # a checkout that was not installed with ``pip install -e .``
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import devices

import rtmidi

from devices.events import STATUS, EventQueue

FRAME_S = 1 / 60


def jack_running() -> bool:
    """Whether a JACK server (the one JACK_DEFAULT_SERVER names, or the default) answers."""
    if shutil.which("jack_wait") is None:
        return False
    return subprocess.run(["jack_wait", "-c"], capture_output=True, text=True).stdout.strip() == "running"


def start_jack(rate: int, period: int, log) -> subprocess.Popen:
    """Start a dummy-driver JACK server, its messages to ``log``, and wait until it answers."""
    if shutil.which("jackd") is None:
        sys.exit("bench_midi: jackd is not installed (apt-get install jackd2)")
    name = os.environ.get("JACK_DEFAULT_SERVER", "default")
    proc = subprocess.Popen(
        ["jackd", "-n", name, "-r", "-d", "dummy", "-r", str(rate), "-p", str(period)],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    if subprocess.run(["jack_wait", "-w", "-t", "10"], capture_output=True).returncode != 0:
        proc.kill()
        sys.exit("bench_midi: jackd did not start")
    return proc


def jack_number(tool: str, fallback: int) -> int:
    """A number a JACK tool prints (``jack_bufsize``, ``jack_samplerate``), or ``fallback``."""
    try:
        out = subprocess.run([tool], capture_output=True, text=True, timeout=5).stdout.split()
        return int(out[-1])
    except (OSError, ValueError, IndexError, subprocess.TimeoutExpired):
        return fallback


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, round(q * (len(s) - 1)))]


def spin(stop: threading.Event) -> None:
    """Keep the interpreter busy (pure Python, holding the GIL in 5 ms slices) until ``stop``."""
    x = 0
    while not stop.is_set():
        for i in range(10_000):
            x += i


def run(count: int, gap: float) -> dict:
    """Send ``count`` paced CCs, each (controller, value) pair unique, and time each one's event."""
    client = f"facepuppet-bench-{os.getpid()}"
    out = rtmidi.MidiOut(rtmidi.API_UNIX_JACK, name=client)
    out.open_virtual_port("out")
    events = EventQueue()
    dev = devices.open_device(f"midi://{client}:out?api=jack&profile=none", events, clock=time.monotonic)
    sent: dict[tuple[str, float], float] = {}
    delivered: dict[tuple[str, float], float] = {}
    stamped: dict[tuple[str, float], float] = {}
    try:
        time.sleep(0.05)
        for i in range(20):  # warm-up, not timed
            out.send_message([0xB0, 119, i])
            time.sleep(gap)
        time.sleep(0.05)
        events.drain()
        for i in range(count):
            n, v = 20 + (i // 128) % 64, i % 128
            key = (f"cc{n}", v / 127)
            sent[key] = time.monotonic()
            out.send_message([0xB0, n, v])
            deadline = time.monotonic() + gap
            while (left := deadline - time.monotonic()) > 0:  # drain like a frame loop while pacing
                e = events.get(left)
                if e is not None and e.control != STATUS:
                    delivered[(e.control, e.value)] = time.monotonic()
                    stamped[(e.control, e.value)] = e.t
        end = time.monotonic() + 0.5
        while len(stamped) < len(sent) and (left := end - time.monotonic()) > 0:
            e = events.get(left)
            if e is not None and e.control != STATUS:
                delivered[(e.control, e.value)] = time.monotonic()
                stamped[(e.control, e.value)] = e.t
    finally:
        dev.close()
        out.close_port()
        out.delete()
    keys = [k for k in sent if k in stamped]
    return {
        "sent": len(sent),
        "received": len(keys),
        "stamped_ms": [(stamped[k] - sent[k]) * 1e3 for k in keys],
        "delivered_ms": [(delivered[k] - sent[k]) * 1e3 for k in keys],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=500, help="CCs to send (default 500)")
    ap.add_argument("--gap", type=float, default=0.002, help="seconds between sends (default 0.002)")
    ap.add_argument("--rate", type=int, default=48000, help="sample rate of a server this script starts")
    ap.add_argument("--period", type=int, default=64, help="frames per period of a server this script starts")
    ap.add_argument("--busy", action="store_true", help="run a CPU-bound Python thread beside the driver")
    args = ap.parse_args()

    with tempfile.TemporaryFile(mode="w+") as log:
        own = None if jack_running() else start_jack(args.rate, args.period, log)
        stop = threading.Event()
        if args.busy:
            threading.Thread(target=spin, args=(stop,), daemon=True).start()
        try:
            frames = jack_number("jack_bufsize", args.period)
            rate = jack_number("jack_samplerate", args.rate)
            r = run(args.count, args.gap)
        finally:
            stop.set()
            if own is not None:
                own.terminate()
                own.wait(5)
        log.seek(0)
        late = sum("JackEngine::XRun" in line for line in log)
    period_ms = frames / rate * 1e3
    target_ms = FRAME_S * 1e3 + period_ms
    server = "started by this script" if own is not None else "already running"
    print(f"JACK: {frames} frames at {rate} Hz = {period_ms:.3f} ms a period ({server})")
    lost = r["sent"] - r["received"]
    busy = ", a busy Python thread beside the driver" if args.busy else ""
    print(f"sent {r['sent']} CCs {args.gap * 1e3:.1f} ms apart{busy}; received {r['received']}, lost {lost}")
    if own is not None:
        print(f"jackd reported {late} late clients (xruns; a late client loses that period's MIDI)")
    if not r["received"]:
        sys.exit("bench_midi: no events came back")
    print(f"{'latency (ms)':<34}{'median':>8}{'p90':>8}{'p99':>8}{'max':>8}")
    rows = (("send -> event stamped (driver)", "stamped_ms"), ("send -> event drained (loop)", "delivered_ms"))
    for label, key in rows:
        xs = r[key]
        print(f"{label:<34}{statistics.median(xs):8.3f}{pct(xs, 0.9):8.3f}{pct(xs, 0.99):8.3f}{max(xs):8.3f}")
    med, p99 = statistics.median(r["stamped_ms"]), pct(r["stamped_ms"], 0.99)
    verdict = "PASS" if med <= target_ms and p99 <= target_ms else "FAIL"
    print(
        f"target: median and p99 within one 60 Hz frame + one JACK period = {target_ms:.3f} ms: {verdict} "
        f"(median {med / period_ms:.2f} periods, p99 {p99 / period_ms:.2f} periods)"
    )


if __name__ == "__main__":
    main()
