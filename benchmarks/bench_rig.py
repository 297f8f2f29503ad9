"""Per-frame cost of solving marker and landmark captures onto the ICT face rig, against scipy in the same run.

Run from the repository root: ``python benchmarks/bench_rig.py [--quick]``. For the 39-marker layout and the 68
iBUG landmarks it makes two captures from the rig itself (in mm, with a moving head, no noise): a real
performance (the shipped Live Link Face take's ARKit weights, played on the rig) and a worst case (random sparse
weights, every frame unrelated to the last, so no warm start helps). It times:

* the whole frame (pose and weights, :meth:`RigSolver.solve` with the scale given), ours against the same
  Gauss-Newton solve with scipy's ``lsq_linear`` (bounded-variable least squares) as its inner bounded solver;
* the inner bounded least squares alone on the frames' own systems: :func:`box_qp` cold and warm-started (from
  the answer of a nearby frame) against ``lsq_linear`` ("bvls" and "trf").

The two solves agree to rounding (their largest weight difference is printed). The target is under 1 ms a frame
for 39 markers and for 68 landmarks on the performance.
"""

from __future__ import annotations

import argparse
import csv
import time

import numpy as np
from rich.console import Console
from rich.table import Table
from scipy.linalg import cholesky, solve_triangular
from scipy.optimize import lsq_linear
from scipy.spatial.transform import Rotation

from puppet.capture.capture import Capture
from puppet.face.rig import FaceRig, load_rig
from puppet.face.rig_solve import RigSolver, box_qp
from puppet.resources import data_path


def lsq_linear_qp(H: np.ndarray, g: np.ndarray, x0: np.ndarray | None = None, method: str = "bvls"):
    """``min x^T H x / 2 - g^T x`` on [0, 1] through scipy: with H = L L^T it is ``|L^T x - L^-1 g|^2 / 2``."""
    L = cholesky(H, lower=True)
    res = lsq_linear(L.T, solve_triangular(L, g, lower=True), bounds=(0.0, 1.0), method=method, tol=1e-12)
    return res.x, 1


class ScipySolver(RigSolver):
    """The same solve with scipy's bounded least squares inside."""

    bounded_solver = staticmethod(lsq_linear_qp)


def performance_weights(rig: FaceRig) -> np.ndarray:
    """The shipped Live Link Face take's ARKit weights as rig weights (EyeBlinkLeft -> eyeBlink_L; one-sided
    ARKit names drive both sides of the rig; TongueOut has no shape)."""
    with data_path("livelinkface_sentien.csv").open(newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], np.array([[float(x) for x in r[2 : len(rows[0])]] for r in rows[1:]])
    W = np.zeros((len(body), rig.n_shapes))
    for j, name in enumerate(header[2:]):
        base = name[0].lower() + name[1:]
        for suffix, side in (("Left", "_L"), ("Right", "_R")):
            if base.endswith(suffix):
                base = base[: -len(suffix)] + side
        for candidate in (base, base + "_L", base + "_R"):
            if candidate in rig.names:
                W[:, rig.index(candidate)] = body[:, j]
    return np.clip(W, 0.0, 1.0)


def random_weights(rig: FaceRig, n: int, rng: np.random.Generator) -> np.ndarray:
    W = np.zeros((n, rig.n_shapes))
    for i in range(n):
        pick = rng.choice(rig.n_shapes, int(rng.integers(3, 9)), replace=False)
        W[i, pick] = rng.uniform(0, 1, len(pick))
        W[i, pick[0]] = 1.0
    return W


def capture_of(rig: FaceRig, markers: dict[str, int], W: np.ndarray, rate: float = 60.0) -> Capture:
    """The rig's markers for weights W, in mm, under a slowly turning and drifting head."""
    verts = np.array(list(markers.values()))
    at = rig.geometry(W)[:, verts].astype(np.float64) * 10.0
    t = np.arange(len(W)) / rate
    turn = np.c_[0.15 * np.sin(0.7 * t), 0.3 * np.sin(0.45 * t + 1.0), 0.08 * np.sin(1.1 * t)]
    rots = Rotation.from_rotvec(turn).as_matrix()
    drift = np.c_[20 * np.sin(0.3 * t), 10 * np.sin(0.5 * t), 600 + 15 * np.sin(0.2 * t)]
    return Capture(np.einsum("nij,nmj->nmi", rots, at) + drift[:, None, :], list(markers), rate=rate)


def per_frame_ms(solver: RigSolver, capture: Capture, repeats: int) -> tuple[float, object]:
    """The solve's time a frame, at the regularisation the capture's noise picks (the pilot solve that picks
    it runs once, untimed: it is a capture's cost, not a frame's)."""
    if solver.regularisation is None:
        solver.regularisation = solver.noise_lambda(capture.frames[:, solver._columns(capture)], 0.1)
    times, result = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        result = solver.solve(capture, units_scale=0.1)
        times.append((time.perf_counter() - t) / capture.n_frames * 1e3)
    return float(np.median(times)), result


def systems(solver: RigSolver, capture: Capture, result) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Each frame's final bounded least-squares system (H, g) and its answer, as the solve met them."""
    out = []
    for i in range(capture.n_frames):
        y = capture.frames[i] * 0.1 @ result.rotations[i].T + result.translations[i]
        H, g, *_ = solver._reduced(solver._full, y, False)
        out.append((H, -g, result.weights[i]))
    return out


def median_us(fn, items, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        for item in items:
            t = time.perf_counter()
            fn(item)
            times.append(time.perf_counter() - t)
    return float(np.median(times) * 1e6)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer frames and repeats (a smoke run)")
    args = parser.parse_args()
    n_frames, repeats, n_scipy = (120, 2, 40) if args.quick else (600, 5, 200)
    rig = load_rig()
    rng = np.random.default_rng(0)
    performance = performance_weights(rig)[:n_frames]
    worst = random_weights(rig, n_frames, rng)

    frame = Table(title="one frame: pose and weights (median ms a frame)")
    for col in ("markers", "capture", "ours ms", "solves", "bvls ms", "bvls / ours", "max |dw|"):
        frame.add_column(col, justify="right")
    inner = Table(title="the bounded least squares alone, on the frames' own systems (median us)")
    for col in ("markers", "ours cold", "ours warm", "bvls", "trf", "bvls / cold", "bvls / warm"):
        inner.add_column(col, justify="right")
    target = {}
    for marker_set in ("layout39", "ibug68"):
        markers = rig.markers(marker_set)
        ours, theirs = RigSolver(rig, markers), ScipySolver(rig, markers)
        label = str(len(markers))
        for name, W in (("performance", performance), ("random", worst)):
            capture = capture_of(rig, markers, W)
            ours.regularisation = theirs.regularisation = None  # each capture picks its own
            ours_ms, result = per_frame_ms(ours, capture, repeats)
            short = capture.copy(frames=capture.frames[:n_scipy])
            scipy_ms, reference = per_frame_ms(theirs, short, 1)
            dw = float(np.abs(result.weights[:n_scipy] - reference.weights).max())
            frame.add_row(
                label, name, f"{ours_ms:.3f}", f"{result.solves.mean():.1f}", f"{scipy_ms:.3f}",
                f"{scipy_ms / ours_ms:.1f}", f"{dw:.1e}",
            )  # fmt: skip
            if name == "performance":
                target[label] = ours_ms
                found = systems(ours, capture, result)[: n_scipy // 2]
                near = [(H, g, found[max(i - 1, 0)][2]) for i, (H, g, _) in enumerate(found)]
                cold = median_us(lambda s: box_qp(s[0], s[1]), found, repeats)
                warm = median_us(lambda s: box_qp(s[0], s[1], s[2]), near, repeats)
                bvls = median_us(lambda s: lsq_linear_qp(s[0], s[1]), found, 1)
                trf = median_us(lambda s: lsq_linear_qp(s[0], s[1], method="trf"), found, 1)
                inner.add_row(
                    label, f"{cold:.0f}", f"{warm:.0f}", f"{bvls:.0f}", f"{trf:.0f}",
                    f"{bvls / cold:.1f}", f"{bvls / warm:.1f}",
                )  # fmt: skip
    console = Console()
    console.print(frame)
    console.print(inner)
    print("markers: 39 (the layout), 68 (iBUG). performance: the shipped Live Link Face take played on the rig;")
    print("random: unrelated sparse weights (no warm start helps); both in mm under a moving head. solves: linear")
    print("solves a frame. bvls: the same Gauss-Newton solve with scipy's lsq_linear inside, on the first")
    print(f"{n_scipy} frames; max |dw|: its largest weight difference from ours. cold/warm: box_qp from nothing /")
    print("from the previous frame's answer.")
    for label, ms in target.items():
        print(f"target: under 1 ms a frame for {label} markers: {'met' if ms < 1 else 'not met'} ({ms:.3f} ms)")


if __name__ == "__main__":
    main()
