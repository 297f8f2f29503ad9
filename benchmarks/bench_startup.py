"""Start-up: how long the commands a user types first take, from the command to the first frame or the exit.

Run from the repository root: ``python benchmarks/bench_startup.py [--repeats N]``. It times, as a user runs
them, ``facepuppet perform --seconds 0`` (the studio window on the embedded default under Xvfb, started by the
script when no display is set: it draws its first frame, then exits), timed to the first frame on screen (the
window's first buffer swap, which a probe wrapped around it reports) and to its exit, ``facepuppet analyze`` and
``facepuppet record --device sim://sim_demo --seconds 0`` (time to exit: the model, mapping and device opened,
nothing recorded). Each runs once on an empty cache (the first run on a machine: the face model is fitted), then
``--repeats`` times on the cache that run filled. The reference, in the same run: the interpreter starting and
importing numpy. Target: the studio's first frame under 2 s with the cache filled.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_window import start_xvfb  # noqa: E402

TARGET_S = 2.0


FIRST_FRAME = """
import sys, time
import puppet.studio.window as w
flip = w.StudioWindow._flip
def first(self):
    flip(self)
    if not getattr(w, "_told", False):
        w._told = True
        print(f"first frame at {time.time():.6f}", file=sys.stderr, flush=True)
w.StudioWindow._flip = first
from puppet.cli.main import main
sys.exit(main(sys.argv[1:]))
"""
"""``facepuppet ARGS`` that also says (on stderr) the wall-clock time its window's first frame was on screen: the
benchmark's own probe, wrapped around the window's buffer swap."""


def timed(cmd: list[str], env: dict[str, str], cwd: str) -> float:
    """Seconds from starting ``cmd`` to its exit (which must be 0), or to the first frame it reports."""
    t = time.time()
    proc = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, check=False)
    took = time.time() - t
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}")
    for line in proc.stderr.splitlines():
        if line.startswith("first frame at "):
            return float(line.split()[-1]) - t
    return took


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="runs of each command on the filled cache")
    args = ap.parse_args()
    xvfb = start_xvfb("1280x720")
    exe = [sys.executable, "-m", "puppet.cli"]
    commands = {
        "perform (first frame)": [sys.executable, "-c", FIRST_FRAME, "perform", "--seconds", "0"],
        "perform --seconds 0 (exit)": [*exe, "perform", "--seconds", "0"],
        "analyze": [*exe, "analyze"],
        "record --seconds 0": [*exe, "record", "--device", "sim://sim_demo", "--seconds", "0", "-o", "t.take"],
    }
    refs = {
        "python -c pass": [sys.executable, "-c", "pass"],
        "python -c 'import numpy'": [sys.executable, "-c", "import numpy"],
    }
    root = str(Path(__file__).resolve().parent.parent)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, FACEPUPPET_CACHE=str(Path(tmp) / "cache"), SDL_AUDIODRIVER="dummy")
            env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
            cold = {name: timed(cmd, env, tmp) for name, cmd in commands.items()}
            warm: dict[str, list[float]] = {name: [] for name in {**refs, **commands}}
            for _ in range(args.repeats):  # interleaved, so that every command sees the same load
                for name, cmd in {**refs, **commands}.items():
                    warm[name].append(timed(cmd, env, tmp))
    finally:
        if xvfb is not None:
            xvfb.terminate()
    table = Table(title=f"start-up, seconds (median of {args.repeats} on a filled cache; min; the first run)")
    for col in ("command", "median", "min", "empty cache", "median / python"):
        table.add_column(col, justify="right")
    base = statistics.median(warm["python -c pass"])
    for name in warm:
        med = statistics.median(warm[name])
        first = f"{cold[name]:.2f}" if name in cold else ""
        table.add_row(name, f"{med:.2f}", f"{min(warm[name]):.2f}", first, f"{med / base:.1f}")
    Console().print(table)
    first = statistics.median(warm["perform (first frame)"])
    verdict = "met" if first < TARGET_S else "NOT met"
    print(f"the studio's first frame on screen: {first:.2f} s after the command; under {TARGET_S:g} s: {verdict}")


if __name__ == "__main__":
    main()
