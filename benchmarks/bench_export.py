"""Benchmark for take exports: the time to write a 10-minute take (60 fps, the default model's k components)
to each format puppet.export writes, with the file's size.

Run from the repository root with ``python benchmarks/bench_export.py``; ``--quick`` is a smoke run (one minute).
CSV, TRC, C3D and glTF export the whole take, the best of ``--repeats`` runs. The MP4 renders offscreen (EGL; a
software rasteriser where there is no GPU) at a small size, so it renders only the first ``--mp4-seconds`` of the
take and the table extrapolates that time to the whole take, saying so: a one-frame video gives the fixed cost
(context, shaders, encoder start) and the rest is taken to scale with the number of frames.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

try:
    import puppet.export as export
except ImportError:  # a checkout that was not installed with ``pip install -e .``
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import puppet.export as export

from puppet.capture.formats import read_capture  # noqa: E402
from puppet.face.fit import build_model  # noqa: E402
from puppet.resources import synthetic_capture_path  # noqa: E402
from puppet.takes.take import Take  # noqa: E402


def make_take(k: int, minutes: float, rate: float, seed: int = 0) -> Take:
    """A long take of smooth coefficients: a few sines per component, of random frequencies and phases."""
    rng = np.random.default_rng(seed)
    n = int(round(minutes * 60.0 * rate))
    t = np.arange(n) / rate
    c = np.zeros((n, k))
    for _ in range(3):
        f = rng.uniform(0.05, 1.5, k)
        phase = rng.uniform(0, 2 * np.pi, k)
        c += 0.8 * np.sin(2 * np.pi * f[None, :] * t[:, None] + phase[None, :])
    return Take(t, c, metadata={"rate": rate, "slate": "bench"})


def time_export(take: Take, path: Path, model, repeats: int, **kwargs) -> float:
    """Best wall time of ``repeats`` exports of ``take`` to ``path``."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        export.export_take(take, path, model, progress=False, **kwargs)
        best = min(best, time.perf_counter() - t0)
    return best


def _size(path: Path) -> str:
    n = path.stat().st_size
    return f"{n / 1e6:.1f} MB" if n >= 1e5 else f"{n / 1e3:.1f} kB"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=10.0, help="length of the take (default 10)")
    p.add_argument("--rate", type=float, default=60.0, help="frame rate of the take (default 60)")
    p.add_argument("--repeats", type=int, default=3, help="runs of each export, the best reported (default 3)")
    p.add_argument("--mp4-seconds", type=float, default=10.0, help="seconds of the take rendered (default 10)")
    p.add_argument("--size", default="320x240", help="video size, WIDTHxHEIGHT (default 320x240)")
    p.add_argument("--levels", type=int, default=2, help="subdivision level for glTF and video (default 2)")
    p.add_argument("--quick", action="store_true", help="smoke run: a 1-minute take, 2 s of video, 1 repeat")
    args = p.parse_args(argv)
    if args.quick:
        args.minutes, args.mp4_seconds, args.repeats = 1.0, 2.0, 1
    size = tuple(int(v) for v in args.size.lower().split("x"))

    console = Console(highlight=False, width=120)
    model, _ = build_model(read_capture(synthetic_capture_path()))
    take = make_take(model.k, args.minutes, args.rate)
    take.metadata["model_sha256"] = model.hash()
    table = Table(
        title=f"Export of a {args.minutes:g}-minute take: {take.n_frames} frames at {args.rate:g} fps, "
        f"k = {model.k} (best of {args.repeats})"
    )
    for col in ("format", "what is timed", "seconds", "frames / s", "file"):
        table.add_column(col, justify="right" if col in ("seconds", "frames / s", "file") else "left")

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        for ext in (".csv", ".trc", ".c3d", ".glb"):
            path = out / f"take{ext}"
            secs = time_export(take, path, model, args.repeats, levels=args.levels)
            what = f"whole take (levels {args.levels})" if ext == ".glb" else "whole take"
            table.add_row(ext, what, f"{secs:.3f}", f"{take.n_frames / secs:,.0f}", _size(path))

        n_video = int(round(args.mp4_seconds * args.rate))
        clip = Take(take.times[:n_video], take.coeffs[:n_video], metadata=dict(take.metadata))
        path = out / "take.mp4"
        one = Take(take.times[:1], take.coeffs[:1], metadata=dict(take.metadata))
        try:
            fixed = time_export(one, out / "one.mp4", model, 1, levels=args.levels, size=size)
            secs = time_export(clip, path, model, 1, levels=args.levels, size=size)
        except Exception as exc:  # no OpenGL context: say so and keep the other rows
            table.add_row(".mp4", f"skipped: {exc}", "-", "-", "-")
        else:
            # a one-frame video is the fixed cost (context, shaders, encoder); the rest scales with the frames
            per_frame = max(secs - fixed, 0.0) / max(n_video - 1, 1)
            whole = fixed + per_frame * (take.n_frames - 1)
            table.add_row(
                ".mp4",
                f"{args.mp4_seconds:g} s at {size[0]}x{size[1]}, both faces",
                f"{secs:.2f}",
                f"{n_video / secs:,.0f}",
                _size(path),
            )
            table.add_row(
                ".mp4",
                f"whole take, extrapolated: {fixed:.2f} s + {per_frame * 1e3:.1f} ms a frame",
                f"~{whole:.0f}",
                f"{1.0 / per_frame:,.0f}" if per_frame > 0 else "-",
                "-",
            )
    console.print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
