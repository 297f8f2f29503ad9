"""The paper's PCA on a rig performance's head geometry: the rig-space fit against scikit-learn on the dense
matrix, in the same run, and a check that both find the same subspace.

Run from the repository root: ``python benchmarks/bench_rig_fit.py`` (``--quick`` for a smoke run). The
performance is the real Live Link Face range-of-motion take in ``../shared/data/arkit-captures/`` when it is
there (4,030 frames), else the shipped one repeated to 4,000 frames; the geometry is the ICT head's vertices that
the expressions move (D = 3 x 21,104 = 63,312 values a frame). scikit-learn fits the (N, D) matrix with its
fastest solver for a few components (randomized SVD); facepuppet fits the same PCA as an R x R problem in the
deltas' metric and never forms the matrix.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from puppet.capture.arkit import rig_weights
from puppet.capture.formats import read_capture
from puppet.face.fit import fit_rig_space
from puppet.resources import data_path

ROOT = Path(__file__).resolve().parents[1]
REAL = ROOT.parent / "shared" / "data" / "arkit-captures" / "livelinkface_alex_rom_3.csv"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1,000 frames")
    ap.add_argument("-k", type=int, default=10, help="components (default 10)")
    args = ap.parse_args()
    from sklearn.decomposition import PCA

    head = np.load(data_path("ict_head.npz"))
    names = [str(n) for n in head["names"]]
    cap = read_capture(REAL if REAL.is_file() else data_path("livelinkface_sentien.csv"))
    W, _ = rig_weights(cap, names)
    W = np.nan_to_num(W)
    n = 1000 if args.quick else 4000
    W = np.resize(W, (n, W.shape[1])) if len(W) < n else W[:n]
    deltas, neutral = head["deltas"], head["neutral"]
    moving = np.abs(deltas).max(axis=(0, 2)) > 1e-6
    t0 = time.perf_counter()
    ours = fit_rig_space(W, deltas, neutral, k=args.k)
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    B = deltas[:, moving].reshape(len(deltas), -1)
    X = W.astype(np.float32) @ B
    X += neutral[moving].reshape(1, -1)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    pca = PCA(n_components=args.k, svd_solver="randomized", random_state=0).fit(X)
    t_sk = time.perf_counter() - t0
    E = ours.components.reshape(args.k, -1, 3)[:, moving].reshape(args.k, -1)
    cos = np.linalg.svd(E @ pca.components_.T.astype(np.float64), compute_uv=False)
    table = Table(
        title=f"PCA of {n} frames x D = {X.shape[1]} (k = {args.k}, source {cap.source and Path(cap.source).name})"
    )
    for col in ("fit", "seconds", "ratio to scikit-learn"):
        table.add_column(col, justify="right")
    table.add_row("scikit-learn randomized (dense matrix)", f"{t_sk:.2f}", "1.00")
    table.add_row("  building the dense matrix", f"{t_build:.2f}", "")
    table.add_row("facepuppet rig-space (no matrix)", f"{t_ours:.3f}", f"{t_ours / t_sk:.4f}")
    Console().print(table)
    Console().print(
        f"same subspace: smallest principal cosine {cos.min():.9f}; PC1 explains "
        f"{ours.explained_variance_ratio[0]:.1%} (scikit-learn {pca.explained_variance_ratio_[0]:.1%})"
    )


if __name__ == "__main__":
    main()
