"""Frame rate of the real studio window under Xvfb, playing the default capture at 1280x720.

Run from the repository root: ``python benchmarks/bench_window.py [--frames N] [--levels L] [--model M --face F]``.
It starts its own Xvfb (or uses $DISPLAY when set), opens the window exactly as ``facepuppet perform`` does, plays
the capture and reports frames per second and the CPU time per frame, against an empty frame (clear and swap only)
measured in the same run as the reference.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import time
from pathlib import Path


def start_xvfb(size: str) -> subprocess.Popen | None:
    """Start Xvfb on a free display and point DISPLAY at it; None when a display is already set."""
    if os.environ.get("DISPLAY"):
        return None
    if shutil.which("Xvfb") is None:
        raise SystemExit("Xvfb is not installed (apt-get install xvfb xauth) and no DISPLAY is set")
    n = next(i for i in range(90, 140) if not Path(f"/tmp/.X11-unix/X{i}").exists())
    proc = subprocess.Popen(
        ["Xvfb", f":{n}", "-screen", "0", f"{size}x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    for _ in range(200):
        if Path(f"/tmp/.X11-unix/X{n}").exists():
            break
        time.sleep(0.05)
    os.environ["DISPLAY"] = f":{n}"
    return proc


def measure(win, frames: int, empty: bool = False) -> tuple[float, float]:
    """Frames per second (wall) and CPU milliseconds per frame over ``frames`` frames."""
    pg = win.pygame
    for _ in range(10):
        win.frame(pg.event.get())
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(frames):
        if empty:
            win.ctx.screen.use()
            win.ctx.clear(0.1, 0.1, 0.1)
            pg.display.flip()
        else:
            win.frame(pg.event.get())
    win.ctx.finish()
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    return frames / wall, 1000 * cpu / frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--levels", type=int, default=3)
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--capture", help="capture to play (default: the embedded real performance on the head)")
    ap.add_argument("--model", help="face model .npz (default: fitted from the capture)")
    ap.add_argument("--face", help="the right-hand face .npz, e.g. a mesh face from bench_retarget.py --save")
    args = ap.parse_args()
    xvfb = start_xvfb(args.size)
    try:
        from rich.console import Console
        from rich.table import Table

        from puppet.live.stage import open_stage
        from puppet.studio.window import StudioWindow

        ses = open_stage(args.capture, model=args.model, face=args.face)
        size = tuple(int(v) for v in args.size.split("x"))
        win = StudioWindow(
            ses.model, ses.new_face, ses.scores, ses.rate, size=size, levels=args.levels, vsync=False
        )
        win.state.toggle_play()
        renderer = win.ctx.info["GL_RENDERER"]
        ref_fps, ref_cpu = measure(win, args.frames, empty=True)
        fps, cpu = measure(win, args.frames)
        win.show_markers = True
        fps_m, cpu_m = measure(win, args.frames)
        win.close()
        right = f", right face {args.face}" if args.face else ""
        table = Table(title=f"studio window under Xvfb, {args.size}, {renderer}, level {args.levels}{right}")
        for col in ("frame", "fps", "CPU ms / frame", "fps / empty frame's"):
            table.add_column(col, justify="right")
        table.add_row("empty (clear + swap): reference", f"{ref_fps:.1f}", f"{ref_cpu:.2f}", "1.00")
        table.add_row("two faces + panel, playing", f"{fps:.1f}", f"{cpu:.2f}", f"{fps / ref_fps:.2f}")
        table.add_row("... with markers overlaid", f"{fps_m:.1f}", f"{cpu_m:.2f}", f"{fps_m / ref_fps:.2f}")
        Console().print(table)
        print(f"target: 60 fps at 1280x720; {'met' if fps >= 60 else 'not met'} ({fps:.1f} fps)")
    finally:
        if xvfb is not None:
            xvfb.terminate()


if __name__ == "__main__":
    main()
