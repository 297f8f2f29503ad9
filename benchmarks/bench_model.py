"""Benchmarks for the PCA face model: fitting against scikit-learn, and per-frame reconstruction against the
memory bandwidth measured in the same run.

Run from the repository root with ``python benchmarks/bench_model.py``; ``--quick`` is a smoke run and ``--json
FILE`` keeps the numbers. benchmarks/README.md says what each table means.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import scipy
import scipy.linalg
from rich.console import Console
from rich.table import Table
from threadpoolctl import ThreadpoolController, threadpool_info, threadpool_limits

try:
    import puppet.face.model as pm
except ImportError:  # a checkout that was not installed with ``pip install -e .``
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import puppet.face.model as pm

K = 20
"""Components fitted and reconstructed throughout, as in the frame loop."""

SKIP_OVER_S = {"full": 30.0, "quick": 2.0}
"""A scikit-learn solver whose single fit is predicted to take longer than this (seconds) is skipped."""

PASS_DEG = 0.1
"""Two fits span the same subspace when their largest principal angle is under this many degrees."""

FULL_SIZES = [(300, 117, 7), (2000, 117, 7), (2000, 30000, 3)]
QUICK_SIZES = [(300, 117, 3), (2000, 117, 3), (600, 4000, 2)]
SK_SOLVERS = ["full", "covariance_eigh", "randomized", "arpack"]


# ---------------------------------------------------------------------------------------------------- helpers
def face_data(n: int, d: int, noise: float = 0.01, factors: int = 40, seed: int = 0) -> np.ndarray:
    """(n, d) frames: a mean face plus ``factors`` latent factors of stddev 10 * 0.85**i on a random orthonormal
    basis, plus isotropic Gaussian noise carrying the fraction ``noise`` of the signal's total variance."""
    rng = np.random.default_rng(seed)
    r = min(factors, d)
    basis, _ = np.linalg.qr(rng.standard_normal((d, r)))
    scales = 10.0 * 0.85 ** np.arange(r)
    X = (rng.standard_normal((n, r)) * scales) @ basis.T
    X += 100.0 + 20.0 * rng.standard_normal(d)
    X += math.sqrt(noise * float(np.sum(scales**2)) / d) * rng.standard_normal((n, d))
    return X


def time_each(fns: dict[str, Callable[[], Any]], repeats: int) -> tuple[dict[str, list[float]], dict[str, Any]]:
    """For each callable in turn: one warm-up call (its result kept), then ``repeats`` timed calls back to back;
    returns the times in seconds and the warm-up results. (Interleaving the methods instead slows the small
    multi-threaded fits several-fold on this machine, as BLAS threads park and wake between unlike calls.)"""
    results: dict[str, Any] = {}
    times: dict[str, list[float]] = {}
    for name, fn in fns.items():
        results[name] = fn()
        gc.collect()
        gc.disable()
        try:
            times[name] = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                fn()
                times[name].append(time.perf_counter() - t0)
        finally:
            gc.enable()
    return times, results


def per_call(fn: Callable[[], Any], inner: int, repeats: int) -> list[float]:
    """Seconds per call of ``fn``: ``repeats`` averages over ``inner`` back-to-back calls, after a warm-up."""
    for _ in range(min(inner, 100)):
        fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        out.append((time.perf_counter() - t0) / inner)
    return out


def max_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Largest principal angle, in degrees, between the row spaces of two (k, D) component matrices."""
    return float(np.degrees(scipy.linalg.subspace_angles(a.T, b.T).max()))


def fmt_ms(seconds: float) -> str:
    """Milliseconds with about three significant figures."""
    ms = seconds * 1e3
    return f"{ms:.2f}" if ms < 10 else f"{ms:.1f}" if ms < 1000 else f"{ms:,.0f}"


def cpu_seconds() -> tuple[float, float] | None:
    """(busy CPU seconds of the whole machine, CPU seconds of this process), to see who else ran meanwhile."""
    try:
        fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)
    t = os.times()
    return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK"), t.user + t.system


def l3_bytes() -> int | None:
    """The last-level cache size that Linux reports for CPU 0, if any."""
    best = None
    for index in Path("/sys/devices/system/cpu/cpu0/cache").glob("index*"):
        try:
            level = int((index / "level").read_text())
            size = (index / "size").read_text().strip()
        except (OSError, ValueError):
            continue
        scale = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30}.get(size[-1:], 1)
        value = int(size.rstrip("KMG")) * scale
        if level >= 3 and (best is None or value > best):
            best = value
    return best


# ---------------------------------------------------------------------------------------------------- machine
def measure_machine(quick: bool) -> dict[str, Any]:
    """The dgemm rate (for predicting slow solvers) and streaming bandwidths over arrays far larger than L3."""
    rng = np.random.default_rng(0)
    a = rng.random((1500, 1500))
    gemm = 2 * 1500**3 / min(per_call(lambda: a @ a, 1, 5))  # best of 5: the prediction wants the peak
    l3 = l3_bytes()
    nbytes = max(1 << 30, 2 * (l3 or 0))
    threads = os.cpu_count() or 1
    big = np.ones(nbytes // 4, dtype=np.float32)  # one buffer: first-touching pages costs ~2 s per GiB here
    parts = np.array_split(big, threads)
    src, dst = np.array_split(big, 2)
    reps = 3 if quick else 7
    with ThreadPoolExecutor(threads) as pool:
        read_1 = nbytes / float(np.median(per_call(lambda: np.add.reduce(big), 1, reps)))
        read_n = nbytes / float(np.median(per_call(lambda: list(pool.map(np.add.reduce, parts)), 1, reps)))
    copy_1 = 2 * src.nbytes / float(np.median(per_call(lambda: np.copyto(dst, src), 1, reps)))
    return {
        "cpus": threads,
        "l3_bytes": l3,
        "stream_bytes": nbytes,
        "dgemm_flops": gemm,
        "read_bw_1thread": read_1,
        "read_bw_all_threads": read_n,
        "copy_bw_1thread": copy_1,
        "bound_bw": max(read_1, read_n),
    }


def predict_sklearn_s(solver: str, n: int, d: int, machine: dict[str, Any]) -> float:
    """A rough single-fit time for a scikit-learn solver, to skip the hopeless ones: LAPACK factorisations taken
    at a quarter of the dgemm rate, ARPACK as 5 * (2k + 1) memory-bound passes of A and A.T over X."""
    lapack = machine["dgemm_flops"] / 4
    lo, hi = min(n, d), max(n, d)
    if solver == "full":  # thin SVD (gesdd): about 4 m n^2 + 22 n^3 flops
        return (4 * hi * lo**2 + 22 * lo**3) / lapack
    if solver == "covariance_eigh":  # X.T @ X, then eigh with vectors (about 9 d^3 flops)
        return 2 * n * d * d / machine["dgemm_flops"] + 9 * d**3 / lapack
    if solver == "arpack":
        return 5 * (2 * K + 1) * 2 * 8 * n * d / machine["bound_bw"]
    return 0.0


# ---------------------------------------------------------------------------------------------------- fit
def solver_only(
    Xc: np.ndarray, solver: str, controller: ThreadpoolController, limit: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """The solver ``fit`` would run on an already centred matrix, under the same BLAS thread limit (set through
    a cached controller, 0.01 ms) and with none of fit()'s bookkeeping."""
    with controller.limit(limits=limit, user_api="blas"):
        if solver == "covariance":
            return pm._solve_covariance(Xc, None)
        if solver == "gram":
            return pm._solve_gram(Xc, K)
        if solver == "svd":
            return pm._solve_svd(Xc, K)
        return pm._solve_randomized(Xc, K)


def bench_fit(
    sizes: list[tuple[int, int, int]], noise: float, machine: dict[str, Any], skip_over: float
) -> list[dict[str, Any]]:
    """Fit ours and every applicable scikit-learn solver at each size; times, ratios and subspace angles."""
    from sklearn.decomposition import PCA

    controller = ThreadpoolController()
    out = []
    for n, d, repeats in sizes:
        X = face_data(n, d, noise)
        Xc = X - X.mean(axis=0)
        auto = pm.pick_solver(n, d, K)
        limit = 1 if n * d <= 400_000 else None  # fit() limits BLAS to one thread for small matrices
        fns: dict[str, Callable[[], Any]] = {
            "ours": lambda X=X: pm.FaceModel.fit(X, k=K),
            "solver": lambda Xc=Xc, auto=auto, limit=limit: solver_only(Xc, auto, controller, limit),
        }
        skipped = {}
        for s in SK_SOLVERS:
            predicted = predict_sklearn_s(s, n, d, machine)
            if predicted > skip_over:
                skipped[s] = predicted
            else:
                fns[s] = lambda X=X, s=s: PCA(n_components=K, svd_solver=s, random_state=0).fit(X).components_
        times, results = time_each(fns, repeats)
        ours = results["ours"]
        rows = []
        for name in ["ours", "solver", *SK_SOLVERS]:
            if name not in fns and name not in skipped:
                continue
            row: dict[str, Any] = {"name": name}
            if name in skipped:
                row.update(skipped=True, predicted_s=skipped[name])
            else:
                row.update(skipped=False, times_s=times[name], median_s=float(np.median(times[name])))
                if name in SK_SOLVERS:
                    row["angle_deg"] = max_angle_deg(ours.components, results[name])
            rows.append(row)
        sk = [r for r in rows if r["name"] in SK_SOLVERS and not r["skipped"]]
        fastest = min(sk, key=lambda r: r["median_s"])
        out.append(
            {
                "n": n,
                "d": d,
                "repeats": repeats,
                "auto_solver": ours.metadata["solver"],
                "rows": rows,
                "fastest_sklearn": fastest["name"],
                "ratio_ours_to_fastest": rows[0]["median_s"] / fastest["median_s"],
                "max_angle_deg": max(r["angle_deg"] for r in sk),
            }
        )
        del X, Xc, results, fns
        gc.collect()
    return out


def threadpool_overhead() -> dict[str, float]:
    """Seconds per enter/exit of ``threadpool_limits(1)`` (what fit() pays) and of a cached controller's limit."""
    controller = ThreadpoolController()

    def fresh() -> None:
        with threadpool_limits(1):
            pass

    def cached() -> None:
        with controller.limit(limits=1, user_api="blas"):
            pass

    return {
        "threadpool_limits_s": float(np.median(per_call(fresh, 20, 7))),
        "cached_controller_s": float(np.median(per_call(cached, 200, 7))),
    }


# ---------------------------------------------------------------------------------------------------- reconstruct
def toy_model(d: int, k: int, seed: int = 0, components: np.ndarray | None = None) -> pm.FaceModel:
    """A model with random orthonormal components (no fit needed to time reconstruction)."""
    rng = np.random.default_rng(seed)
    if components is None:
        components = np.linalg.qr(rng.standard_normal((d, k)))[0].T.copy()
    return pm.FaceModel(rng.standard_normal(d), components, np.geomspace(10, 0.5, k), np.full(k, 1.0 / k))


def bench_reconstruct(machine: dict[str, Any], quick: bool) -> dict[str, Any]:
    """Per-frame ``reconstruct(c, out=...)`` time, warm and cache-cold, with all and with one BLAS thread,
    against the bandwidth bound; the cases alternate round by round so they see the same machine."""
    rng = np.random.default_rng(1)
    c = rng.standard_normal(K).astype(np.float32)
    rounds = 5 if quick else 15
    default_threads = max((i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"), default=1)
    controller = ThreadpoolController()

    tiny = toy_model(3, 1)
    one, out3 = np.ones(1, dtype=np.float32), np.empty(3, dtype=np.float32)
    small = toy_model(117, K)
    out117 = np.empty(117, dtype=np.float32)
    rows = [
        {"d": 3, "k": 1, "cache": "warm", "threads": default_threads, "models": 1, "note": "floor"},
        {"d": 117, "k": K, "cache": "warm", "threads": default_threads, "models": 1},
    ]
    rows[0]["times_s"] = per_call(lambda: tiny.reconstruct(one, out=out3), 2000, rounds)
    rows[1]["times_s"] = per_call(lambda: small.reconstruct(c, out=out117), 2000, rounds)

    # cache-cold: cycle through enough models that their bases together are twice the last-level cache
    d = 90000
    basis_bytes = (K + 1) * d * 4
    llc = machine["l3_bytes"] or (32 << 20)
    count = max(2, min(400, math.ceil(2 * llc / basis_bytes)))
    shared = np.linalg.qr(rng.standard_normal((d, K)))[0].T.copy()
    models = [toy_model(d, K, seed=i, components=shared) for i in range(count)]
    for m in models:
        m.basis(np.float32)
    warm = models[0]
    out = np.empty(d, dtype=np.float32)
    cases = {}
    for threads in (default_threads, 1):
        for cache in ("warm", "cold"):
            cases[cache, threads] = {"d": d, "k": K, "cache": cache, "threads": threads, "times_s": []}
            cases[cache, threads]["models"] = 1 if cache == "warm" else count
    per_call(lambda: warm.reconstruct(c, out=out), 20, 1)
    for _ in range(rounds):
        for threads in (default_threads, 1):
            with controller.limit(limits=threads, user_api="blas"):
                cases["warm", threads]["times_s"] += per_call(lambda: warm.reconstruct(c, out=out), 20, 1)
                cold = cases["cold", threads]["times_s"]
                for m in models[1:]:
                    t0 = time.perf_counter()
                    m.reconstruct(c, out=out)
                    cold.append(time.perf_counter() - t0)
    rows += list(cases.values())

    for row in rows:
        row["median_s"] = float(np.median(row["times_s"]))
        row["bytes"] = (row["k"] + 2) * row["d"] * 4
        row["bound_s"] = row["bytes"] / machine["bound_bw"]
        row["ratio"] = row["median_s"] / row["bound_s"]
    return {"rows": rows, "blas_threads": default_threads, "rounds": rounds}


# ---------------------------------------------------------------------------------------------------- output
def print_fit(console: Console, fits: list[dict[str, Any]], overhead: dict[str, float]) -> None:
    """Table 1: every fit at every size, then the summary: ours against scikit-learn's fastest."""
    labels = {
        "ours": "facepuppet fit (auto: {auto})",
        "solver": "  facepuppet solver only ({auto})",
        "full": "sklearn full",
        "covariance_eigh": "sklearn covariance_eigh",
        "randomized": "sklearn randomized",
        "arpack": "sklearn arpack",
    }
    table = Table(title=f"1. Fit, k = {K}: median of repeats after one warm-up (ms)")
    for col, just in [("N x D", "left"), ("method", "left"), ("median", "right"), ("min-max", "right")]:
        table.add_column(col, justify=just)
    for col in ("ours / this", "max angle to ours (deg)", f"< {PASS_DEG} deg"):
        table.add_column(col, justify="right")
    for i, fit in enumerate(fits):
        size = f"{fit['n']} x {fit['d']} ({fit['repeats']}x)"
        ours = fit["rows"][0]["median_s"]
        for j, row in enumerate(fit["rows"]):
            label = labels[row["name"]].format(auto=fit["auto_solver"])
            if row["skipped"]:
                table.add_row(size if j == 0 else "", label, "skipped", f"~{row['predicted_s']:,.1f} s predicted")
                continue
            t = row["times_s"]
            angle = row.get("angle_deg")
            table.add_row(
                size if j == 0 else "",
                label,
                fmt_ms(row["median_s"]),
                f"{fmt_ms(min(t))}-{fmt_ms(max(t))}",
                f"{ours / row['median_s']:.2f}",
                "" if angle is None else f"{angle:.1e}",
                "" if angle is None else ("pass" if angle < PASS_DEG else "FAIL"),
                end_section=j == len(fit["rows"]) - 1 and i < len(fits) - 1,
            )
    console.print(table)

    summary = Table(title="1b. Ours against scikit-learn's fastest solver at each size")
    left = ("N x D", "auto solver", "sklearn fastest")
    for col in (*left[:2], "ours (ms)", left[2], "(ms)", "ours / fastest", "max angle (deg)", "same subspace"):
        summary.add_column(col, justify="left" if col in left else "right")
    for fit in fits:
        fastest = next(r for r in fit["rows"] if r["name"] == fit["fastest_sklearn"])
        summary.add_row(
            f"{fit['n']} x {fit['d']}",
            fit["auto_solver"],
            fmt_ms(fit["rows"][0]["median_s"]),
            fit["fastest_sklearn"],
            fmt_ms(fastest["median_s"]),
            f"{fit['ratio_ours_to_fastest']:.2f}",
            f"{fit['max_angle_deg']:.1e}",
            "pass" if fit["max_angle_deg"] < PASS_DEG else "FAIL",
        )
    console.print(summary)
    console.print(
        f"  'max angle' is the largest principal angle between our {K} components and each scikit-learn fit's "
        f"(over all solvers in 1b).\n"
        f"  fit() limits BLAS to one thread for small matrices through a cached ThreadpoolController "
        f"({overhead['cached_controller_s'] * 1e3:.3f} ms; threadpool_limits() would cost "
        f"{overhead['threadpool_limits_s'] * 1e3:.2f} ms, rescanning every loaded library)."
    )


def print_reconstruct(console: Console, rec: dict[str, Any], machine: dict[str, Any]) -> None:
    """Table 2: time per frame against the bandwidth bound for the bytes a frame must move."""
    table = Table(title="2. Per-frame reconstruct(c, out=...), float32: median time against the bandwidth bound")
    for col in ("D", "k", "basis + out", "cache", "BLAS threads", "per frame (us)", "bound (us)", "time / bound"):
        table.add_column(col, justify="left" if col == "cache" else "right")
    table.add_column("note")
    for row in rec["rows"]:
        floor = bool(row.get("note"))
        if floor:
            note = "numpy call floor: a 1-component, 3-value model"
        elif row["d"] < 1000:
            note = "floor-dominated (numpy call overhead, not bytes)"
        elif row["cache"] == "warm":
            note = "basis stays in cache: may beat the DRAM bound"
        else:
            verdict = "within" if row["ratio"] <= 3 else "NOT within"
            note = f"{verdict} 3x of the DRAM bound (cycling {row['models']} models)"
        table.add_row(
            str(row["d"]),
            str(row["k"]),
            f"{row['bytes'] / 1e3:,.1f} kB",
            row["cache"],
            str(row["threads"]),
            f"{row['median_s'] * 1e6:,.1f}",
            "" if floor else f"{row['bound_s'] * 1e6:,.2f}",
            "" if floor else f"{row['ratio']:.2f}",
            note,
        )
    console.print(table)
    l3 = machine["l3_bytes"]
    console.print(
        f"  bound = ((k + 1) * D * 4 read + D * 4 written) / {machine['bound_bw'] / 1e9:.1f} GB/s, the best read "
        f"bandwidth measured here: np.add.reduce over a {machine['stream_bytes'] / 2**30:.1f} GiB float32 array "
        f"(L3 {'unknown' if l3 is None else f'{l3 / 2**20:.0f} MiB'}), "
        f"{machine['read_bw_1thread'] / 1e9:.1f} GB/s on 1 thread, "
        f"{machine['read_bw_all_threads'] / 1e9:.1f} GB/s split over {machine['cpus']} threads; "
        f"np.copyto streams {machine['copy_bw_1thread'] / 1e9:.1f} GB/s (read + write, 1 thread).\n"
        f"  cold rows cycle through models whose bases total twice the last-level cache, so each frame reads its "
        f"basis from DRAM; the D = 90000 cases alternate over {rec['rounds']} rounds."
    )


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks, print the tables and optionally write the numbers as JSON."""
    parser = argparse.ArgumentParser(description="Benchmark FaceModel fitting and per-frame reconstruction.")
    parser.add_argument("--quick", action="store_true", help="fewer repeats and a smaller large size (smoke run)")
    parser.add_argument("--json", metavar="FILE", type=Path, help="write every number to FILE")
    parser.add_argument(
        "--noise", type=float, default=0.01, help="noise variance over the signal's total variance (0.01)"
    )
    args = parser.parse_args(argv)
    try:
        import sklearn
    except ImportError:
        print("scikit-learn is needed for the comparison: pip install -e '.[bench]'", file=sys.stderr)
        return 2
    console = Console() if sys.stdout.isatty() else Console(width=160)
    t0 = time.perf_counter()
    cpu_start = cpu_seconds()
    machine = measure_machine(args.quick)
    mode = "quick" if args.quick else "full"
    fits = bench_fit(QUICK_SIZES if args.quick else FULL_SIZES, args.noise, machine, SKIP_OVER_S[mode])
    overhead = threadpool_overhead()  # after the fits, with the same libraries loaded as fit() saw
    print_fit(console, fits, overhead)
    rec = bench_reconstruct(machine, args.quick)
    print_reconstruct(console, rec, machine)
    wall = time.perf_counter() - t0
    cpu_end = cpu_seconds()
    others = None
    if cpu_start and cpu_end:
        others = max(0.0, (cpu_end[0] - cpu_start[0]) - (cpu_end[1] - cpu_start[1])) / (wall * machine["cpus"])
    cpus = machine["cpus"]
    busy = "" if others is None else f"; other processes kept {100 * others:.0f}% of the {cpus} CPUs busy"
    gflops = machine["dgemm_flops"] / 1e9
    console.print(f"  {wall:.0f} s in all; noise {args.noise}; dgemm {gflops:.0f} GFLOP/s (best of 5){busy}")
    if args.json:
        report = {
            "args": {"quick": args.quick, "noise": args.noise},
            "versions": {
                "python": platform.python_version(),
                "numpy": np.__version__,
                "scipy": scipy.__version__,
                "sklearn": sklearn.__version__,
            },
            "machine": machine,
            "other_processes_cpu_fraction": others,
            "threadpool_overhead": overhead,
            "fit": fits,
            "reconstruct": rec,
        }
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
