"""The studio window's CPU work a frame, counted in instructions under valgrind's callgrind: a figure that stays
the same from one run to the next, where frame rates on a shared machine swing by a third within the hour.

Run from the repository root: ``python benchmarks/bench_window_instructions.py [--frames N] [--scales 1,0.5]
[--pythonpath DIR]`` (``DIR``: another checkout of the project to count instead, e.g. the code before a change).
For each scale it starts Xvfb and the window (as ``bench_window.py`` does, the level of detail that software GL
draws, playing the default capture), runs a few frames uninstrumented so every shader is compiled, then counts
every thread's instructions (the rasteriser's included) over ``--frames`` frames, and the same for an empty frame
(clear and swap) as the reference. Needs ``valgrind``; each scale takes a minute or two.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import os, sys, time
sys.path.insert(0, os.environ["FP_ROOT"])
from puppet.live.stage import open_stage
from puppet.studio.window import StudioWindow

ses = open_stage(None)
win = StudioWindow(ses.model, ses.new_face, ses.scores, ses.rate, size=(1280, 720), vsync=False, adaptive=True)
win.adaptive = False
win.render_scale = float(os.environ["FP_SCALE"])
win.state.toggle_play()
empty = os.environ["FP_EMPTY"] == "1"
pg = win.pygame
mark = os.environ["FP_MARK"]


def frame():
    if empty:
        win.ctx.screen.use()
        win.ctx.clear(0.1, 0.1, 0.1)
        pg.display.flip()
    else:
        win.frame(pg.event.get(), dt=1 / 60)


for _ in range(8):
    frame()
win.ctx.finish()
open(mark + ".ready", "w").close()
while not os.path.exists(mark + ".go"):
    time.sleep(0.05)
for _ in range(int(os.environ["FP_FRAMES"])):
    frame()
win.ctx.finish()
open(mark + ".done", "w").close()
while not os.path.exists(mark + ".end"):
    time.sleep(0.05)
win.close()
"""


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 900.0) -> None:
    start = time.monotonic()
    while not path.exists():
        if proc.poll() is not None:
            raise SystemExit(f"the window under valgrind exited early (code {proc.returncode})")
        if time.monotonic() - start > timeout:
            proc.kill()
            raise SystemExit(f"the window under valgrind took over {timeout:.0f} s to get to {path.suffix}")
        time.sleep(0.2)


def count(scale: float, frames: int, empty: bool, work: Path, root: Path = ROOT, tries: int = 3) -> float:
    """Instructions (millions) a frame over ``frames`` frames at ``scale`` (or of the empty frame); a run whose
    instrumentation did not switch on (callgrind missed the command) is run again."""
    for attempt in range(tries):
        got = _count_once(scale, frames, empty, work / f"{'empty' if empty else scale}-{attempt}", root)
        if got > 0:
            return got
    raise SystemExit("callgrind counted nothing in three runs (is callgrind_control able to reach the process?)")


def _count_once(scale: float, frames: int, empty: bool, work: Path, root: Path) -> float:
    work.mkdir(parents=True)
    n = next(i for i in range(150, 250) if not Path(f"/tmp/.X11-unix/X{i}").exists())
    xvfb = subprocess.Popen(
        ["Xvfb", f":{n}", "-screen", "0", "1280x720x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    mark = work / f"run{n}"
    out = work / f"callgrind{n}.out"
    child = work / "child.py"
    child.write_text(CHILD)
    env = dict(
        os.environ,
        DISPLAY=f":{n}",
        FP_ROOT=str(root),
        FP_SCALE=str(scale),
        FP_EMPTY="1" if empty else "0",
        FP_FRAMES=str(frames),
        FP_MARK=str(mark),
    )
    try:
        for _ in range(100):
            if Path(f"/tmp/.X11-unix/X{n}").exists():
                break
            time.sleep(0.05)
        proc = subprocess.Popen(
            ["valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}"]
            + [sys.executable, str(child)],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        _wait_for(Path(str(mark) + ".ready"), proc)
        subprocess.run(["callgrind_control", "-i", "on", str(proc.pid)], check=True, capture_output=True)
        time.sleep(1.0)  # callgrind takes the command at its next check
        Path(str(mark) + ".go").touch()
        _wait_for(Path(str(mark) + ".done"), proc)
        subprocess.run(["callgrind_control", "-i", "off", str(proc.pid)], check=True, capture_output=True)
        Path(str(mark) + ".end").touch()
        proc.wait(timeout=300)
    finally:
        xvfb.terminate()
    total = 0
    for path in work.glob(out.name + "*"):
        for line in path.read_text(errors="replace").splitlines():
            if line.startswith("totals:"):
                total += int(line.split()[1])
                break
    return total / frames / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--scales", default="1,0.5", help="the face views' resolutions to count, e.g. 1,0.5")
    ap.add_argument("--pythonpath", type=Path, default=ROOT, help="the checkout whose window is counted")
    args = ap.parse_args()
    for tool in ("valgrind", "callgrind_control", "Xvfb"):
        if shutil.which(tool) is None:
            raise SystemExit(f"{tool} is not installed (apt-get install valgrind xvfb)")
    from rich.console import Console
    from rich.table import Table

    scales = [float(s) for s in args.scales.split(",")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        root = args.pythonpath.resolve()
        ref = count(1.0, args.frames, True, work, root)
        rows.append(("empty frame (clear + swap): reference", ref))
        for scale in scales:
            rows.append(
                (
                    f"two faces (level of detail), views at {scale:.0%}",
                    count(scale, args.frames, False, work, root),
                )
            )
    which = "" if root == ROOT else f", the code in {root.name}"
    table = Table(title=f"studio window at 1280x720 under callgrind, {args.frames} frames each{which}")
    for col in ("frame", "M instructions / frame", "/ empty frame's"):
        table.add_column(col, justify="right")
    for name, value in rows:
        table.add_row(name, f"{value:.1f}", f"{value / ref:.0f}")
    Console().print(table)


if __name__ == "__main__":
    main()
