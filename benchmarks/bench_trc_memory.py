"""Peak memory of ``facepuppet analyze`` on a large TRC file, against the file's size (target: under 3x).

Run from the repository root: ``python benchmarks/bench_trc_memory.py`` (``--mb N`` for another size, default
200; ``--rate R`` for the capture's frame rate, default 60; ``--keep`` to keep the file and print where it is).
The TRC is the synthetic speech capture of ``puppet/capture/synth.py`` (39 markers, its dropouts included), a new
seed every 5,000 frames, written block by block by the TRC writer in a child process, so that making it holds
one block at a time and this process stays small (it imports the standard library only: a child's peak, as the
kernel counts it, includes the process it was forked from). ``facepuppet analyze`` (``python -m puppet.cli``)
then runs on it in a child, whose peak resident memory is the kernel's own count for that child alone
(``wait4``'s ``ru_maxrss``), printed with the file size, the ratio and whether the target is met. In the same
run, for reference: the peak of a bare ``python -c "import numpy"`` (the interpreter's floor) and the size of
the capture as float64 and float32 arrays. A second child runs the same analysis with each stage wrapped
(reading, cleaning: gap filling, cubic interpolation, PCA imputation, head stabilisation; the fit, the
descriptions, the scores) and prints the RSS at its entry and exit and the peak inside it, the kernel's
high-water mark reset at every stage boundary (``/proc/self/clear_refs``); ``--no-stages`` skips it.

``--pythonpath DIR`` runs the children on another copy of the ``puppet`` package (for instance the code before a
change, exported with ``git archive HEAD puppet``), the file still being written by this checkout.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_RATIO = 3.0
BLOCK_FRAMES = 5000
N_MARKERS = 39


def _status(key: str) -> int:
    """A ``/proc/self/status`` memory figure in bytes (0 where there is none)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def write_trc(path: Path, megabytes: float, rate: float) -> int:
    """Write a synthetic TRC of about ``megabytes`` MB (10^6 bytes) block by block; returns its frame count."""
    from puppet.capture.formats import trc
    from puppet.capture.synth import synthesize

    first, _ = synthesize(n_frames=BLOCK_FRAMES, rate=rate, seed=0)
    with open(path, "w", encoding="utf-8", newline="") as fh:
        # the frame count from the first block's bytes a frame, so the header is right the first time
        sample = io.StringIO(newline="")
        trc.write_rows(sample, first)
        per_frame = len(sample.getvalue()) / BLOCK_FRAMES  # ASCII: a character a byte
        n_total = max(BLOCK_FRAMES, int(megabytes * 1e6 / per_frame))
        fh.write("\n".join(trc.header_lines(first, path.name, n_total)) + "\n")
        done, seed = 0, 0
        while done < n_total:
            n = min(BLOCK_FRAMES, n_total - done)
            cap = first if seed == 0 and n == BLOCK_FRAMES else synthesize(n_frames=n, rate=rate, seed=seed)[0]
            cap.start_time = done / rate
            trc.write_rows(fh, cap, first_frame=done + 1)
            done += n
            seed += 1
    return n_total


def run_child(argv: list[str], env: dict[str, str], log: Path) -> tuple[int, int, float]:
    """Run ``argv``; returns (exit status, peak resident bytes of that child alone, wall seconds)."""
    t0 = time.perf_counter()
    with open(log, "wb") as out:
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=env, cwd=log.parent)
        _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, usage.ru_maxrss * 1024, time.perf_counter() - t0


# ------------------------------------------------------------------------------------ the per-stage child

STAGES = (
    ("puppet.capture.formats", ("read_capture",), "read"),
    ("puppet.face.fit", ("build_model",), "build_model"),
    ("puppet.face.fit", ("clean",), "clean"),
    ("puppet.capture.clean", ("_fill_gaps", "fill_gaps"), "fill_gaps"),  # the first name the module has
    ("puppet.capture.clean", ("_interpolate",), "interpolate"),
    ("puppet.capture.clean", ("_pca_impute",), "pca_impute"),
    ("puppet.capture.clean", ("_stabilise", "stabilise"), "stabilise"),
    ("puppet.face.fit", ("describe",), "describe"),
    ("puppet.face.fit", ("scores",), "scores"),
)
"""(module, the function's names, newest first, stage): the functions wrapped in the per-stage run."""


def stage_child(trc_path: str, out_json: str) -> int:
    """``facepuppet analyze`` with each stage wrapped; writes the events (stage, enter/exit, RSS, peak since the
    last event) to ``out_json``."""
    import importlib

    events: list[tuple[str, str, int, int]] = []
    can_reset = True

    def mark(name: str, what: str) -> None:
        nonlocal can_reset
        events.append((name, what, _status("VmRSS"), _status("VmHWM")))
        if can_reset:
            try:
                with open("/proc/self/clear_refs", "w") as fh:
                    fh.write("5")  # the high-water mark back to the present RSS
            except OSError:
                can_reset = False

    def wrap(fn, name):
        def inner(*args, **kwargs):
            mark(name, "enter")
            try:
                return fn(*args, **kwargs)
            finally:
                mark(name, "exit")

        return inner

    mark("start", "enter")
    for module, attrs, name in STAGES:
        mod = importlib.import_module(module)
        attr = next((a for a in attrs if hasattr(mod, a)), None)
        if attr is not None:
            setattr(mod, attr, wrap(getattr(mod, attr), name))
    from puppet.face.model import FaceModel

    fit = FaceModel.fit.__func__
    FaceModel.fit = classmethod(wrap(fit, "fit"))
    from puppet.cli.main import main

    mark("imports", "exit")
    status = main(["analyze", trc_path])
    mark("end", "exit")
    with open(out_json, "w") as fh:
        json.dump({"events": events, "reset": can_reset, "status": status}, fh)
    return 0


def stage_table(events: list, reset: bool) -> list[tuple[str, int, int, int]]:
    """(stage indented by its depth, RSS at entry, RSS at exit, peak inside) for each wrapped call, in call
    order; the peak is the high-water mark of the segments inside the call (the RSS at its boundaries where the
    mark cannot be reset)."""
    rows: list[tuple[str, int, int, int]] = []
    open_: list[list] = []  # [name, rss at entry, peak so far, its row]
    for name, what, rss, hwm in events:
        for entry in open_:
            entry[2] = max(entry[2], hwm if reset else rss)
        if what == "enter" and name != "start":
            open_.append([name, rss, rss, len(rows)])
            rows.append((name, rss, rss, rss))
        elif what == "exit" and open_ and open_[-1][0] == name:
            _, r0, peak, idx = open_.pop()
            rows[idx] = ("  " * len(open_) + name, r0, rss, peak)
    # runs of the same stage (one interpolation a marker) as one row: the first entry, last exit, highest peak
    merged: list[tuple[str, int, int, int]] = []
    count = 0
    for row in rows:
        if merged and merged[-1][0].split(" x")[0] == row[0]:
            count += 1
            last = merged[-1]
            merged[-1] = (f"{row[0]} x{count}", last[1], row[2], max(last[3], row[3]))
        else:
            count = 1
            merged.append(row)
    return merged


# ------------------------------------------------------------------------------------------------ main


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--mb", type=float, default=200.0, help="size of the TRC in MB (default 200, at least 5000 frames)"
    )
    ap.add_argument("--rate", type=float, default=60.0, help="frame rate of the capture (default 60)")
    ap.add_argument("--keep", action="store_true", help="keep the TRC file (its path is printed)")
    ap.add_argument("--no-stages", action="store_true", help="skip the per-stage run")
    ap.add_argument("--pythonpath", metavar="DIR", help="run the children on the puppet package in DIR")
    ap.add_argument("--child-stages", nargs=2, metavar=("TRC", "JSON"), help=argparse.SUPPRESS)
    ap.add_argument("--child-write", metavar="TRC", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child_stages:
        return stage_child(*args.child_stages)
    if args.child_write:
        print(write_trc(Path(args.child_write), args.mb, args.rate))
        return 0

    # the children run in the temporary folder (``python -m`` puts the working folder first on the path) on this
    # checkout's puppet, or the one --pythonpath names
    env = dict(os.environ)
    first = str(Path(args.pythonpath).resolve()) if args.pythonpath else str(ROOT)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [first, env.get("PYTHONPATH")]))
    tmp = Path(tempfile.mkdtemp(prefix="bench_trc_memory_"))
    path = tmp / "big.trc"
    t0 = time.perf_counter()
    # written by a child: this process stays small (stdlib only), since a child's peak as the kernel counts it
    # includes the memory of the process it was forked from
    me = [sys.executable, str(Path(__file__).resolve())]
    made = subprocess.run(
        [*me, "--child-write", str(path), "--mb", str(args.mb), "--rate", str(args.rate)],
        env={**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))},
        cwd=tmp,
        check=True,
        capture_output=True,
        text=True,
    )
    n_frames = int(made.stdout.split()[-1])
    size = path.stat().st_size
    mb = 1e6
    print(
        f"{path.name}: {size / mb:.1f} MB, {n_frames} frames x {N_MARKERS} markers at {args.rate:g} fps "
        f"(written in {time.perf_counter() - t0:.1f} s)"
    )
    f64 = n_frames * N_MARKERS * 3 * 8
    print(f"the capture as arrays: float64 {f64 / mb:.1f} MB, float32 {f64 / 2 / mb:.1f} MB")

    rc, floor, _ = run_child([sys.executable, "-c", "import numpy"], env, tmp / "floor.log")
    print(
        f'floor, python -c "import numpy": peak {floor / mb:.1f} MB (this process: {_status("VmHWM") / mb:.1f} MB)'
    )
    where = subprocess.run(
        [sys.executable, "-c", "import puppet; print(puppet.__file__)"],
        env=env,
        cwd=tmp,
        capture_output=True,
        text=True,
    )
    print(f"children run on the puppet package in {Path(where.stdout.strip()).parent.parent}")
    argv = [sys.executable, "-m", "puppet.cli", "analyze", str(path)]
    rc, peak, wall = run_child(argv, env, tmp / "analyze.log")
    if rc != 0:
        print((tmp / "analyze.log").read_text()[-3000:])
        print(f"facepuppet analyze failed (exit {rc})")
        return 1
    ratio = peak / size
    met = "met" if ratio < TARGET_RATIO else "NOT met"
    print(
        f"facepuppet analyze: peak {peak / mb:.1f} MB = {ratio:.2f}x the file "
        f"(target < {TARGET_RATIO:g}x = {TARGET_RATIO * size / mb:.0f} MB: {met}); "
        f"{(peak - floor) / f64:.2f}x the float64 capture above the floor; {wall:.1f} s"
    )

    if not args.no_stages:
        out = tmp / "stages.json"
        argv = [*me, "--child-stages", str(path), str(out)]
        rc, speak, swall = run_child(argv, env, tmp / "stages.log")
        if rc != 0 or not out.is_file():
            print((tmp / "stages.log").read_text()[-3000:])
            print(f"the per-stage run failed (exit {rc})")
        else:
            data = json.loads(out.read_text())
            how = "high-water mark reset at each boundary" if data["reset"] else "RSS at the boundaries only"
            print(f"per stage ({how}, so this run has no overall peak; {swall:.1f} s), MB:")
            print(f"  {'stage':<22} {'RSS in':>8} {'RSS out':>8} {'peak':>8}")
            for name, r0, r1, p in stage_table(data["events"], data["reset"]):
                print(f"  {name:<22} {r0 / mb:8.1f} {r1 / mb:8.1f} {p / mb:8.1f}")
    if args.keep:
        print(f"kept {path}")
    else:
        for p in tmp.iterdir():
            p.unlink()
        tmp.rmdir()
    return 0


if __name__ == "__main__":
    sys.exit(main())
