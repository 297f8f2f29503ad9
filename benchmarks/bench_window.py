"""Frame rate of the real studio window under Xvfb, playing the default capture at 1280x720.

Run from the repository root: ``python benchmarks/bench_window.py [--frames N] [--levels L] [--model M --face F]``.
It starts its own Xvfb (or uses $DISPLAY when set), opens the window exactly as ``facepuppet perform`` does, plays
the capture and reports frames per second and the CPU time per frame, against an empty frame (clear and swap only)
measured in the same run as the reference: every triangle at every pixel, then the level of detail the window
draws on software GL at fixed view resolutions and adaptively.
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
        rows = []
        ref_fps = None
        for adaptive, scales in ((False, (1.0,)), (True, (1.0, 0.75, 0.5, None))):
            win = StudioWindow(
                ses.model,
                ses.new_face,
                ses.scores,
                ses.rate,
                size=size,
                levels=args.levels,
                vsync=False,
                adaptive=adaptive,
            )
            win.state.toggle_play()
            renderer = win.ctx.info["GL_RENDERER"]
            if ref_fps is None:
                ref_fps, ref_cpu = measure(win, args.frames, empty=True)
                rows.append(("empty (clear + swap): reference", ref_fps, ref_cpu))
            tris = sum(r.n_triangles for r in (win.left, win.right))
            for scale in scales:
                win.adaptive = scale is None
                if scale is None:  # let the window settle on its own scale first
                    win.render_scale = 1.0
                    measure(win, args.frames)
                else:
                    win.render_scale = scale
                fps, cpu = measure(win, args.frames)
                what = "every triangle" if not adaptive else "level of detail"
                how = (
                    f"views at {scale:.0%}"
                    if scale is not None
                    else f"adaptive (settled at {win.render_scale:.0%})"
                )
                rows.append((f"two faces ({what}, {tris:,} triangles), {how}", fps, cpu))
            win.show_markers = True
            fps_m, cpu_m = measure(win, args.frames)
            rows.append(("... with markers overlaid", fps_m, cpu_m))
            win.close()
        right = f", right face {args.face}" if args.face else ""
        table = Table(title=f"studio window under Xvfb, {args.size}, {renderer}, playing{right}")
        for col in ("frame", "fps", "CPU ms / frame", "fps / empty frame's"):
            table.add_column(col, justify="right")
        for name, fps, cpu in rows:
            table.add_row(name, f"{fps:.1f}", f"{cpu:.2f}", f"{fps / ref_fps:.2f}")
        Console().print(table)
        best = max(fps for name, fps, _ in rows[1:] if "markers" not in name)
        print(f"target: 60 fps at 1280x720; {'met' if best >= 60 else 'not met'} (best {best:.1f} fps)")
    finally:
        if xvfb is not None:
            xvfb.terminate()


if __name__ == "__main__":
    main()
