"""Soak: a long `facepuppet record` at 240 Hz from a simulated device, a MIDI device unplugged and replugged every
minute (its JACK port removed and recreated) and an OSC flood in parallel; then the take is killed, recovered and
exported.

    python benchmarks/bench_soak.py                # 30 minutes, as the issue asks
    python benchmarks/bench_soak.py --minutes 2    # a short run

It starts a private JACK server (dummy driver), a MIDI sender in this process (paced CCs on a virtual JACK port
that is closed for two seconds every minute and opened again under the same name), an OSC sender flooding the
recorder's UDP port from this process, and the recorder as a child process. The recorder's memory (VmRSS) is
sampled every 5 s. At the end the recorder is killed with SIGKILL (the worst stop: no summary, no close), the take
is recovered with `facepuppet recover` and exported to CSV, and the script prints: frames against the frames that
the elapsed time holds, any gap in the frame clock (a dropped frame), the MIDI and OSC events the take journaled
against those sent, each disconnect and reconnect the recorder saw, and the memory at one minute and at the end
(growth in MB and MB per hour). The reference in the same run is a bare interpreter's RSS.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RATE = 240.0
MIDI_PORT = "soak-fader"
MIDI_GAP = 1 / 200  # 200 CCs a second: a fader moved hard, well under JACK's burst limit

MAPPING = """version = 1
name = "soak: a simulated fader, a MIDI fader, an OSC fader"

[[map]]
control = "fader1"
target = "pc1"

[[map]]
control = "cc7"
target = "pc2"

[[map]]
control = "/soak/x"
target = "pc3"
input = [-1.0, 1.0]
output = [-2.0, 2.0]
"""


def rss_mb(pid: int) -> float:
    """The resident memory of a process in MB (VmRSS), or NaN once it has gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


def start_jack(name: str) -> subprocess.Popen:
    if shutil.which("jackd") is None:
        sys.exit("jackd is not installed (apt-get install jackd2)")
    proc = subprocess.Popen(
        ["jackd", "-n", name, "-r", "-d", "dummy", "-r", "48000", "-p", "64"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    subprocess.run(["jack_wait", "-w", "-t", "10"], check=True, capture_output=True, env=os.environ)
    return proc


class MidiSender(threading.Thread):
    """Paced CCs on a virtual JACK port; every ``replug_s`` the port is closed for ``gap_s`` and opened again."""

    def __init__(self, stop: threading.Event, replug_s: float = 60.0, gap_s: float = 2.0) -> None:
        super().__init__(name="soak-midi", daemon=True)
        self.stop, self.replug_s, self.gap_s = stop, replug_s, gap_s
        self.sent = 0
        self.replugs = 0

    def run(self) -> None:
        from devices.midi_host import MidiHost

        host = None
        value = 0
        opened_at = 0.0
        while not self.stop.is_set():
            if host is None:
                host = MidiHost()
                host.call("open_out", api="jack", client="soak-sender", virtual=MIDI_PORT)
                opened_at = time.monotonic()
                time.sleep(0.5)  # the recorder sees the port come back before the first CC
            if time.monotonic() - opened_at > self.replug_s:
                host.close()
                host = None
                self.replugs += 1
                self.stop.wait(self.gap_s)
                continue
            value = (value + 1) % 128
            host.notify("send", messages=[[0xB0, 7, value]])
            self.sent += 1
            time.sleep(MIDI_GAP)
        if host is not None:
            host.close()


class OscFlood(threading.Thread):
    """OSC messages to the recorder's UDP port as fast as one Python thread sends them."""

    def __init__(self, stop: threading.Event, port: int) -> None:
        super().__init__(name="soak-osc", daemon=True)
        self.stop, self.port = stop, port
        self.sent = 0

    def run(self) -> None:
        from pythonosc.udp_client import SimpleUDPClient

        client = SimpleUDPClient("127.0.0.1", self.port)
        t0 = time.monotonic()
        while not self.stop.is_set():
            for _ in range(100):
                client.send_message("/soak/x", float(np.sin(time.monotonic() - t0)))
            self.sent += 100
            time.sleep(0.001)  # a flood, but one that leaves the recorder a core


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def plot_memory(samples: list[tuple[float, float]], path: Path, replugs: int) -> None:
    """The recorder's resident memory over the soak as a picture (skipped without matplotlib)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    t = np.array([e for e, _ in samples]) / 60.0
    mb = np.array([m for _, m in samples])
    fig, ax = plt.subplots(figsize=(7, 2.6), dpi=100)
    ax.plot(t, mb, color="#c0504d", lw=1.5)
    ax.set_xlabel("minutes into the take")
    ax.set_ylabel("recorder RSS (MB)")
    ax.set_ylim(0, max(float(np.nanmax(mb)) * 1.25, 1.0) if len(mb) else 1.0)
    ax.set_title(f"facepuppet record at {RATE:g} Hz: MIDI replugged {replugs} times, OSC flood", fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def facepuppet(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "puppet.cli", *args], capture_output=True, text=True, **kw)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=30.0, help="how long to record (default 30)")
    ap.add_argument("--replug", type=float, default=60.0, help="seconds between MIDI unplugs (default 60)")
    ap.add_argument("--keep", metavar="DIR", help="keep the take, its exports and memory.csv in DIR")
    ap.add_argument("--no-flood", action="store_true", help="leave out the OSC flood")
    ap.add_argument("--no-midi", action="store_true", help="leave out the MIDI device")
    ap.add_argument("--gdb", action="store_true", help="run the recorder under gdb (a backtrace if it crashes)")
    args = ap.parse_args()
    seconds = args.minutes * 60

    work = Path(args.keep or tempfile.mkdtemp(prefix="facepuppet-soak-"))
    work.mkdir(parents=True, exist_ok=True)
    jack_name = f"facepuppet-soak-{os.getpid()}"
    os.environ["JACK_DEFAULT_SERVER"] = jack_name
    jack = start_jack(jack_name)
    stop = threading.Event()
    midi = MidiSender(stop, args.replug)
    midi.start()
    time.sleep(1.0)
    port = free_udp_port()
    (work / "soak.toml").write_text(MAPPING, encoding="utf-8")
    take = work / "soak.take"
    log = open(work / "record.log", "w")  # noqa: SIM115 - closed below
    floor = subprocess.Popen([sys.executable, "-c", "import numpy, time; time.sleep(3)"])
    time.sleep(2.0)
    floor_mb = rss_mb(floor.pid)
    floor.wait()
    gdb = ["gdb", "-batch", "-ex", "handle SIGPIPE nostop", "-ex", "run", "-ex", "bt 30", "--args"]
    rec = subprocess.Popen(
        [*(gdb if args.gdb else []), sys.executable, "-m", "puppet.cli", "record", "--device", "sim://sim_demo",
         *([] if args.no_midi else ["--device", f"midi://{MIDI_PORT}?api=jack"]),
         "--device", f"osc://127.0.0.1:{port}",
         "--mapping", str(work / "soak.toml"), "--rate", f"{RATE:g}", "--seconds", f"{seconds + 600:g}",
         "-o", str(take)],
        stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "COLUMNS": "200"},
    )  # fmt: skip
    while not take.exists() and rec.poll() is None:
        time.sleep(0.05)
    t_start = time.monotonic()
    flood = OscFlood(stop, port)
    if not args.no_flood:
        flood.start()
    samples: list[tuple[float, float]] = []
    try:
        from tqdm import tqdm

        bar = tqdm(total=int(seconds), unit="s", desc="soak")
    except ImportError:
        bar = None
    done = 0
    while (elapsed := time.monotonic() - t_start) < seconds and rec.poll() is None:
        samples.append((elapsed, rss_mb(rec.pid)))
        if bar is not None:
            bar.update(int(elapsed) - done)
            bar.set_postfix(rss=f"{samples[-1][1]:.0f} MB", midi=midi.sent, osc=flood.sent, refresh=False)
            done = int(elapsed)
        time.sleep(5.0)
    if bar is not None:
        bar.close()
    said = (work / "record.log").read_text(errors="replace")
    alive = rec.poll() is None and "Fatal Python error" not in said and "SIGSEGV, Segmentation" not in said
    midi_crashes = said.count("the MIDI process crashed")
    rec.send_signal(signal.SIGKILL)
    rec.wait()
    killed_after = time.monotonic() - t_start
    stop.set()
    midi.join(5)
    if flood.is_alive():
        flood.join(5)
    log.close()
    jack.terminate()
    jack.wait(10)
    if not alive:
        print(f"the recorder stopped early (exit {rec.returncode}); its output:")
        print((work / "record.log").read_text()[-3000:])
        return 1

    rv = facepuppet("recover", str(take))
    print(rv.stdout.strip() or rv.stderr.strip())
    recovered = take.with_name(take.stem + ".recovered.take")
    path = recovered if recovered.exists() else take
    from devices.events import STATUS
    from puppet.takes.journal import load_take

    t = load_take(path, allow_unfinished=True)
    steps = np.diff(np.round(t.times * RATE).astype(np.int64))
    gaps = int(np.sum(steps != 1))
    lost_frames = int(np.sum(steps[steps > 1] - 1))
    by_device: dict[str, int] = {}
    status: list[str] = []
    for ev in t.events:
        if ev.control == STATUS:
            status.append(f"{ev.device} {'connected' if ev.value else 'disconnected'} at {ev.t:.1f} s")
        else:
            by_device[ev.device] = by_device.get(ev.device, 0) + 1
    ex = facepuppet("export", str(path), "--to", str(work / "soak.csv"))
    rows = len((work / "soak.csv").read_text().splitlines()) - 1 if ex.returncode == 0 else -1

    with open(work / "memory.csv", "w", encoding="utf-8") as f:
        f.write("elapsed_s,rss_mb\n")
        f.writelines(f"{e:.1f},{s:.1f}\n" for e, s in samples)
    plot_memory(samples, work / "memory.png", midi.replugs)
    rss = np.array([s for _, s in samples if np.isfinite(s)])
    at_minute = next((s for e, s in samples if e >= 60), rss[0] if len(rss) else float("nan"))
    hours = max(killed_after - 60, 1) / 3600
    growth = (rss[-1] - at_minute) if len(rss) else float("nan")
    expected = int(killed_after * RATE)
    print()
    print(f"soak: {killed_after / 60:.1f} min at {RATE:g} Hz, MIDI unplugged and replugged {midi.replugs} times")
    print(f"  frames in the recovered take: {t.n_frames:,} (the elapsed time holds about {expected:,}; the tail")
    print("  after the last flush is lost to SIGKILL by design, at most one flush interval)")
    print(f"  gaps in the frame clock: {gaps} ({lost_frames} frames missing inside the take)")
    print(f"  events journaled: {json.dumps(by_device)}; sent: MIDI {midi.sent:,}, OSC {flood.sent:,}")
    print(f"  device status changes: {len(status)} ({', '.join(status[:4])}{' ...' if len(status) > 4 else ''})")
    print(f"  MIDI process crashes (rtmidi's JACK input; each a disconnect it came back from): {midi_crashes}")
    print(
        f"  memory: {at_minute:.0f} MB at one minute, {rss[-1]:.0f} MB at the end, peak {rss.max():.0f} MB: "
        f"growth {growth:+.1f} MB ({growth / hours:+.1f} MB/h); a bare interpreter with numpy: {floor_mb:.0f} MB"
    )
    print(f"  exported {rows:,} rows to CSV ({'ok' if rows == t.n_frames else 'MISMATCH'})")
    ok = gaps == 0 and rows == t.n_frames and t.n_frames >= expected - int(RATE)
    print(f"  verdict: {'no frame dropped, take recovered and exported' if ok else 'FAILED'}")
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
