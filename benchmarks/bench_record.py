"""Does the take journal keep up? Recording at 240 Hz for 10 minutes (144,000 frames) with no frame dropped.

Run from the repository root: ``python benchmarks/bench_record.py [--minutes 10] [--rate 240]``.

Part 1, simulated clock: the engine (the default face, ``mappings/sim_default.toml``) steps the events of
``mappings/sim_demo.toml`` sampled at its rate on a virtual clock that jumps to each frame's time, so the
``--minutes`` of frames run as fast as the engine and the journal allow; the journal is the real one (its writer
thread writing and fsyncing every 50 ms of real time). This is the hard case for the journal: frames come many
times faster than 240 Hz and the frame loop never sleeps, so it also starves the writer thread of the GIL. It
prints frames written against expected, the throughput, the worst interval between writes to the OS, the
oldest a frame waited to be written (what a SIGKILL can lose), and checks that the file reads back bit for bit.
Part 2, real clock: ``--real-seconds`` (default 5) of a live rig with the simulated device at the same rate, as
``facepuppet record`` runs it, with its late frames and latencies.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from devices.events import ControlEvent
from devices.sim import load_script
from puppet.live.engine import Engine
from puppet.live.mapping import load_mapping
from puppet.live.rig import LiveRig
from puppet.live.stage import open_stage
from puppet.resources import synthetic_capture_path
from puppet.takes.journal import JournalWriter, read_journal
from puppet.takes.library import take_metadata
from puppet.takes.recorder import record

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "mappings" / "sim_demo.toml"
MAPPING = ROOT / "mappings" / "sim_default.toml"


class VirtualClock:
    """A clock that only moves when slept on: the engine never waits and is never late."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        self.now += max(dt, 0.0)


class ScriptedEvents:
    """The events the simulated device would send, sampled at its rate on the virtual clock."""

    def __init__(self, clock: VirtualClock) -> None:
        self.script = load_script(SCRIPT)
        self.clock = clock
        self.t0 = clock()
        self.n = 0

    def drain(self) -> list[ControlEvent]:
        out = []
        period = 1.0 / self.script.rate
        while self.t0 + self.n * period <= self.clock():
            t = self.t0 + self.n * period
            out.extend(ControlEvent("sim:sim_demo", c, v, t, k) for c, v, k in self.script.sample(t - self.t0))
            self.n += 1
        return out


class TeeWriter(JournalWriter):
    """The journal writer, also keeping each frame in memory to check the file against."""

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.kept: list[np.ndarray] = []

    def write_frame(self, t: float, coeffs: np.ndarray) -> None:
        super().write_frame(t, coeffs)
        self.kept.append(np.array(coeffs, dtype=np.float32))


def simulated(model, mapping, minutes: float, rate: float, folder: Path, fsync: bool) -> dict:
    clock = VirtualClock()
    events = ScriptedEvents(clock)
    engine = Engine(model, mapping, rate=rate)
    meta = take_metadata(model, mapping, ["sim://" + SCRIPT.name], rate, "bench_sim")
    path = folder / "bench_sim.take"
    writer = TeeWriter(path, meta, model.k, fsync=fsync)
    seconds = minutes * 60.0
    start = time.perf_counter()
    result = record(engine, events.drain, writer, seconds, clock=clock, sleep=clock.sleep)
    loop_s = time.perf_counter() - start
    writer.close(result.summary())
    wall_s = time.perf_counter() - start
    t0 = time.perf_counter()
    take, complete, report = read_journal(path)
    read_s = time.perf_counter() - t0
    exact = complete and take.coeffs.tobytes() == np.stack(writer.kept).tobytes()
    st = writer.stats
    return {
        "frames": result.frames,
        "expected": result.expected,
        "events": st.events,
        "wall_s": wall_s,
        "loop_s": loop_s,
        "fps": result.frames / loop_s,
        "mb": os.path.getsize(path) / 1e6,
        "mbps": st.bytes / 1e6 / wall_s,
        "flushes": st.flushes,
        "max_gap_ms": st.max_flush_gap_s * 1e3,
        "max_flush_ms": st.max_flush_s * 1e3,
        "max_age_ms": st.max_age_s * 1e3,
        "inline": st.inline_writes,
        "syncs": st.syncs,
        "max_sync_ms": st.max_sync_s * 1e3,
        "read_s": read_s,
        "read_frames": take.n_frames,
        "exact": exact,
    }


def real(model, seconds: float, rate: float, folder: Path, fsync: bool) -> dict:
    rig = LiveRig(model, [f"sim://{SCRIPT}"], MAPPING, rate=rate, wait=True)
    try:
        meta = take_metadata(model, rig.mapping, rig.specs, rate, "bench_real")
        path = folder / "bench_real.take"
        writer = JournalWriter(path, meta, model.k, fsync=fsync)
        result = record(rig.engine, rig.events.drain, writer, seconds)
        writer.close(result.summary())
    finally:
        rig.close()
    take, complete, _ = read_journal(path)
    st = writer.stats
    return {
        "frames": result.frames,
        "expected": result.expected,
        "late": result.late_frames,
        "dropped": result.dropped,
        "read_frames": take.n_frames if complete else -1,
        "max_gap_ms": st.max_flush_gap_s * 1e3,
        "max_age_ms": st.max_age_s * 1e3,
        "inline": st.inline_writes,
        "syncs": st.syncs,
        "max_sync_ms": st.max_sync_s * 1e3,
        **{key: v for key, v in result.latency.items() if key.endswith("_ms")},
    }


def _table(title: str, rows: list[tuple[str, str]]) -> Table:
    t = Table(title=title, show_header=False)
    t.add_column("figure")
    t.add_column("value", justify="right")
    for r in rows:
        t.add_row(*r)
    return t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="simulated take length (default 10)")
    ap.add_argument("--rate", type=float, default=240.0, help="frame rate (default 240)")
    ap.add_argument("--real-seconds", type=float, default=5.0, help="real-clock run length (default 5; 0 skips)")
    ap.add_argument("--no-fsync", action="store_true", help="write without fsync (crash-safe, not power-safe)")
    ap.add_argument("--dir", help="folder for the take files (default: a temporary folder)")
    args = ap.parse_args()
    con = Console(highlight=False)
    model = open_stage(synthetic_capture_path()).model
    mapping = load_mapping(MAPPING, k=model.k)
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        folder = Path(tmp)
        sim = simulated(model, mapping, args.minutes, args.rate, folder, not args.no_fsync)
        rows = [
            ("frames written / expected", f"{sim['frames']:,} / {sim['expected']:,}"),
            ("events journaled", f"{sim['events']:,}"),
            ("engine + journal", f"{sim['loop_s']:.1f} s: {sim['fps']:,.0f} frames/s, "
             f"{sim['fps'] / args.rate:.0f}x real time"),
            ("journal", f"{sim['mb']:.1f} MB, {sim['mbps']:.1f} MB/s, {sim['flushes']} flushes"),
            ("worst flush interval", f"{sim['max_gap_ms']:.1f} ms (longest flush {sim['max_flush_ms']:.1f} ms)"),
            ("oldest unflushed frame", f"{sim['max_age_ms']:.1f} ms"),
            ("written by the frame loop", f"{sim['inline']} of {sim['flushes']} flushes (writer thread starved)"),
            ("fsyncs", f"{sim['syncs']}, longest {sim['max_sync_ms']:.1f} ms"),
            ("read back", f"{sim['read_frames']:,} frames in {sim['read_s']:.2f} s, "
             f"{'bit-exact' if sim['exact'] else 'MISMATCH'}"),
        ]  # fmt: skip
        con.print(_table(f"simulated clock: {args.minutes:g} min at {args.rate:g} Hz, k = {model.k}", rows))
        ok = sim["frames"] == sim["expected"] == sim["read_frames"] and sim["exact"] and sim["max_gap_ms"] <= 100
        if args.real_seconds > 0:
            rt = real(model, args.real_seconds, args.rate, folder, not args.no_fsync)
            rows = [
                ("frames written / expected", f"{rt['frames']:,} / {rt['expected']:,}"),
                ("late / dropped", f"{rt['late']} / {rt['dropped']}"),
                ("read back", f"{rt['read_frames']:,} frames"),
                ("worst flush interval", f"{rt['max_gap_ms']:.1f} ms"),
                ("oldest unflushed frame", f"{rt['max_age_ms']:.1f} ms"),
                ("written by the frame loop", f"{rt['inline']} flushes"),
                ("fsyncs", f"{rt['syncs']}, longest {rt['max_sync_ms']:.1f} ms"),
                ("event latency", f"median {rt.get('median_ms', float('nan')):.2f} ms, "
                 f"p99 {rt.get('p99_ms', float('nan')):.2f} ms"),
            ]  # fmt: skip
            con.print(_table(f"real clock: {args.real_seconds:g} s at {args.rate:g} Hz, live sim device", rows))
            ok = ok and rt["read_frames"] == rt["frames"] and rt["max_gap_ms"] <= 100
    con.print(
        "target met: every frame written and read back bit for bit, flushes at most 100 ms apart"
        if ok
        else "[red]target missed[/]: see the table"
    )


if __name__ == "__main__":
    main()
