"""Cleaning a raw capture before PCA: filling marker gaps and removing head motion.

Real captures lose markers (occlusion, a marker out of view) and the head moves as a whole while the face speaks.
PCA would spend components on both, so gaps are filled (short ones by cubic interpolation in time, long ones by
PCA imputation from the other markers of the same frame) and every frame is aligned rigidly onto a reference head.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from puppet.capture.capture import Capture

DEFAULT_INTERP_SECONDS = 0.05
"""Gaps no longer than this, with data on both sides, are filled by cubic interpolation in time.

Short, because speech moves fast: on the synthetic 15 fps speech capture, cubic interpolation of a single missing
frame errs by about 1.2 mm RMS where PCA imputation from the other markers errs by 0.4 mm (the marker noise). At
15 fps this means every gap goes to PCA; at 120 fps gaps of up to 6 frames are interpolated.
"""

MIN_VISIBLE_FOR_PCA = 0.5
"""A frame needs this fraction of its markers for PCA imputation; gaps through emptier frames are interpolated."""


def interp_gap_frames(rate: float, seconds: float = DEFAULT_INTERP_SECONDS) -> int:
    """The longest gap, in frames at ``rate``, that :func:`fill_gaps` interpolates in time by default."""
    return int(np.floor(seconds * rate + 1e-9))


@dataclass(frozen=True)
class Gap:
    """One run of missing frames of one marker, and how it was filled."""

    marker: str
    start: int
    length: int
    method: str  # "cubic", "pca" or "unfilled"


@dataclass
class FillReport:
    """What :func:`fill_gaps` did: every gap with its method, and the totals."""

    gaps: list[Gap] = field(default_factory=list)
    n_frames: int = 0
    n_markers: int = 0

    @property
    def missing_samples(self) -> int:
        return sum(g.length for g in self.gaps)

    def count(self, method: str) -> int:
        """Marker samples filled by ``method``."""
        return sum(g.length for g in self.gaps if g.method == method)

    def summary(self) -> str:
        """One line for a person: how much was missing and how it was filled."""
        if not self.gaps:
            return "no gaps"
        total = self.n_frames * self.n_markers
        parts = [f"{self.missing_samples} of {total} marker samples missing in {len(self.gaps)} gaps"]
        for method in ("cubic", "pca", "unfilled"):
            n = self.count(method)
            if n:
                parts.append(f"{n} by {'cubic interpolation' if method == 'cubic' else method}")
        return "; ".join(parts)

    def by_marker(self) -> dict[str, tuple[int, int]]:
        """Marker name -> (number of gaps, missing frames), for the markers that had any."""
        out: dict[str, tuple[int, int]] = {}
        for g in self.gaps:
            n, f = out.get(g.marker, (0, 0))
            out[g.marker] = (n + 1, f + g.length)
        return out


def find_gaps(missing: np.ndarray) -> list[tuple[int, int, int]]:
    """Runs of True in an (N, M) mask as (marker, start, length), in marker then time order."""
    runs = []
    n = missing.shape[0]
    for m in range(missing.shape[1]):
        col = np.concatenate(([False], missing[:, m], [False])).astype(np.int8)
        edges = np.flatnonzero(np.diff(col))
        for s, e in zip(edges[::2], edges[1::2], strict=True):
            runs.append((m, int(s), int(min(e, n) - s)))
    return runs


def _interpolate(frames: np.ndarray, m: int, gaps: list[tuple[int, int]]) -> None:
    """Cubic interpolation in time of marker ``m`` over the given (start, length) gaps, in place."""
    valid = np.isfinite(frames[:, m]).all(axis=1)
    t = np.flatnonzero(valid)
    if len(t) < 2:
        return
    from scipy.interpolate import CubicSpline  # here: importing scipy.interpolate costs a second at start-up

    spline = CubicSpline(t, frames[t, m], axis=0) if len(t) >= 4 else None
    for start, length in gaps:
        idx = np.arange(start, start + length)
        if spline is not None:
            frames[idx, m] = spline(idx)
        else:
            for axis in range(3):
                frames[idx, m, axis] = np.interp(idx, t, frames[t, m, axis])


BLOCK_ROWS = 8192
"""Frames a block: means and covariances are summed block by block, so no step holds a second copy of the
frames (at 39 markers a block is 7.7 MB)."""


def _masked_mean(X: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Each column's mean over its finite entries outside ``mask`` (0 for a column with none), by blocks."""
    d = X.shape[1]
    sums, counts = np.zeros(d), np.zeros(d)
    for s in range(0, len(X), BLOCK_ROWS):
        xb = X[s : s + BLOCK_ROWS]
        seen = np.isfinite(xb) & ~mask[s : s + BLOCK_ROWS]
        sums += np.where(seen, xb, 0.0).sum(axis=0)
        counts += seen.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = sums / counts
    return np.where(counts > 0, mean, 0.0)


def _row_blocks(X: np.ndarray, rows: np.ndarray | None):
    """``X`` block by block, only the ``rows`` (a bool mask) when given."""
    for s in range(0, len(X), BLOCK_ROWS):
        xb = X[s : s + BLOCK_ROWS]
        yield xb if rows is None else xb[rows[s : s + BLOCK_ROWS]]


def _covariance(X: np.ndarray, rows: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, int]:
    """Mean, covariance (divided by n - 1) and count of ``X``'s rows (all, or the ``rows`` mask), in two passes
    over blocks: the mean first, then the centred blocks' products, so no centred copy of ``X`` is made."""
    n = len(X) if rows is None else int(rows.sum())
    d = X.shape[1]
    total = np.zeros(d)
    for xb in _row_blocks(X, rows):
        total += xb.sum(axis=0)
    mu = total / max(n, 1)
    cov = np.zeros((d, d))
    for xb in _row_blocks(X, rows):
        xc = xb - mu
        cov += xc.T @ xc
    cov /= max(n - 1, 1)
    return mu, cov, n


def _pca_impute(
    flat: np.ndarray,
    mask: np.ndarray,
    rank: int | None = None,
    iters: int = 20,
    keep: float = 0.999,
    inplace: bool = False,
) -> np.ndarray:
    """Fill the True entries of ``mask`` in (N, D) ``flat`` from the observed values of the same frame, by PCA.

    The basis comes from the complete frames when there are enough of them, else from an EM loop over the
    partly filled matrix. Each frame's missing values are the conditional mean under probabilistic PCA
    (a ridge least-squares fit of the coefficients to the observed values, the prior being each component's
    variance), which keeps a frame with few observed values from overshooting. The basis is the eigenvectors of
    the (D, D) covariance, summed block by block; ``inplace`` fills ``flat`` itself (float64, C order) rather
    than a copy.
    """
    X = flat if inplace else flat.copy()
    col_mean = _masked_mean(X, mask)
    where = np.nonzero(mask)
    X[where] = np.take(col_mean, where[1])
    n, d = X.shape
    max_rank = rank if rank is not None else max(1, min(20, n // 4, d // 3))
    complete = ~mask.any(axis=1)
    from_complete = complete.sum() >= max(3 * max_rank, 20)
    rows = np.flatnonzero(mask.any(axis=1))
    prev = X[where]
    for _ in range(1 if from_complete else iters):
        mu, cov, count = _covariance(X, complete if from_complete else None)
        w, v = np.linalg.eigh(cov)
        # the squared singular values of the centred rows over n - 1, as many as an SVD gives
        keep_n = min(count, d)
        var, vt = np.clip(w[::-1][:keep_n], 0.0, None), v[:, ::-1].T[:keep_n]
        ratio = np.cumsum(var) / max(var.sum(), 1e-300)
        r = int(min(max_rank, np.searchsorted(ratio, keep) + 1, len(var)))
        noise = max(float(var[r:].mean()) if len(var) > r else 0.0, 1e-6 * float(var[0]), 1e-12)
        E = vt[:r]
        prior = noise / np.maximum(var[:r], 1e-300)
        for i in rows:
            obs = ~mask[i]
            Eo = E[:, obs]
            A = Eo @ Eo.T + np.diag(prior)
            c = np.linalg.solve(A, Eo @ (X[i, obs] - mu[obs]))
            X[i, ~obs] = mu[~obs] + c @ E[:, ~obs]
        cur = X[where]
        if np.max(np.abs(cur - prev)) < 1e-6 * (1.0 + np.max(np.abs(cur))):
            break
        prev = cur
    return X


def fill_gaps(
    capture: Capture, max_interp_gap: int | None = None, pca_rank: int | None = None
) -> tuple[Capture, FillReport]:
    """Fill every missing marker sample; return the filled capture and a report of each gap.

    Gaps of at most ``max_interp_gap`` frames (default: :func:`interp_gap_frames` of the capture's rate) with
    data on both sides are interpolated with a cubic spline in time, and so are bounded gaps through frames that
    lack too many markers for PCA. Other gaps, and gaps at the start or end of the take, are imputed by PCA from
    the other markers. A marker missing in every frame cannot be filled and stays NaN (``unfilled``).
    """
    return _fill_gaps(capture, max_interp_gap, pca_rank, inplace=False)


def _fill_gaps(
    capture: Capture, max_interp_gap: int | None, pca_rank: int | None, inplace: bool
) -> tuple[Capture, FillReport]:
    """:func:`fill_gaps`, filling ``capture.frames`` itself with ``inplace`` (a capture of the caller's own, that
    nothing else holds): the result then shares its frames."""
    if max_interp_gap is None:
        max_interp_gap = interp_gap_frames(capture.rate)
    frames = capture.frames if inplace and capture.frames.flags.c_contiguous else capture.frames.copy()
    missing = capture.missing
    report = FillReport(n_frames=capture.n_frames, n_markers=capture.n_markers)
    if not missing.any():
        return capture.copy(frames=frames), report
    n = capture.n_frames
    runs = find_gaps(missing)
    never = missing.all(axis=0)
    sparse = (~missing).mean(axis=1) < MIN_VISIBLE_FOR_PCA
    short: dict[int, list[tuple[int, int]]] = {}
    methods: dict[tuple[int, int], str] = {}
    for m, start, length in runs:
        if never[m]:
            methods[(m, start)] = "unfilled"
        elif (
            start > 0 and start + length < n and (length <= max_interp_gap or sparse[start : start + length].any())
        ):
            short.setdefault(m, []).append((start, length))
            methods[(m, start)] = "cubic"
        else:
            methods[(m, start)] = "pca"
    for m, gaps in short.items():
        _interpolate(frames, m, gaps)
    long_mask = np.zeros_like(missing)
    for m, start, length in runs:
        if methods[(m, start)] == "pca":
            long_mask[start : start + length, m] = True
    if long_mask.any():
        usable = ~never
        mask = np.repeat(long_mask[:, usable], 3, axis=1)
        if usable.all():  # the usual case: imputed in place, no copy of the frames
            _pca_impute(frames.reshape(n, -1), mask, pca_rank, inplace=True)
        else:
            sub = _pca_impute(frames[:, usable].reshape(n, -1), mask, pca_rank, inplace=True)
            frames[:, usable] = sub.reshape(n, -1, 3)
    for m, start, length in runs:
        report.gaps.append(Gap(capture.names[m], start, length, methods[(m, start)]))
    out = capture.copy(frames=frames)
    out.meta["fill"] = report.summary()
    return out, report


# ---------------------------------------------------------------------------------------------- stabilisation


def kabsch(P: np.ndarray, Q: np.ndarray, w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rigid transforms (R, t) taking point sets P onto Q in the least-squares sense, batched over frames.

    ``P`` and ``Q`` are (..., M, 3); ``w`` (..., M) weights (0 for a missing point). Returns R (..., 3, 3) and
    t (..., 3) with ``Q ~ P @ R.T + t``; reflections are excluded.
    """
    if w is None:
        w = np.ones(P.shape[:-1])
    w = w / np.maximum(w.sum(axis=-1, keepdims=True), 1e-300)
    pc = np.einsum("...m,...mi->...i", w, P)
    qc = np.einsum("...m,...mi->...i", w, Q)
    H = np.einsum("...m,...mi,...mj->...ij", w, P - pc[..., None, :], Q - qc[..., None, :])
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
    D = np.zeros(H.shape)
    D[..., 0, 0] = 1.0
    D[..., 1, 1] = 1.0
    D[..., 2, 2] = np.where(d == 0, 1.0, d)
    R = np.swapaxes(Vt, -1, -2) @ D @ np.swapaxes(U, -1, -2)
    t = qc - np.einsum("...ij,...j->...i", R, pc)
    return R, t


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """The similarity ``dst ~ s R src + t`` between corresponding (M, 3) point sets (Umeyama, least squares, no
    reflection); returns ``(s, R, t)``. A ValueError when the source points all coincide."""
    src, dst = np.asarray(src, dtype=np.float64), np.asarray(dst, dtype=np.float64)
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    u, sv, vt = np.linalg.svd(xd.T @ xs)
    e = np.eye(3)
    e[2, 2] = np.sign(np.linalg.det(u @ vt)) or 1.0
    rot = u @ e @ vt
    var = float(np.sum(xs * xs))
    if var <= 0:
        raise ValueError("the points to align all coincide")
    scale = float(np.sum(sv * np.diag(e))) / var
    return scale, rot, mu_d - scale * rot @ mu_s


def rigid_indices(names: Sequence[str], rigid: Sequence[str] | None = None) -> list[int]:
    """Indices of the markers that move with the skull: those named in ``rigid``, else the default layout's
    rigid markers present in ``names``; empty when none match (stabilise then uses every marker)."""
    if rigid is None:
        from puppet.capture.layout import DEFAULT_LAYOUT

        rigid = DEFAULT_LAYOUT.rigid
    wanted = set(rigid)
    return [i for i, n in enumerate(names) if n in wanted]


def stabilise(
    capture: Capture, rigid: Sequence[str] | None = None, iters: int = 3
) -> tuple[Capture, np.ndarray, np.ndarray]:
    """Remove head motion: align every frame rigidly (Procrustes, no scale) onto the mean head.

    The fit uses the rigid markers (forehead, nose bridge, temples: :func:`rigid_indices`) or every marker when
    none are named; missing markers are left out of each frame's fit. The reference is the mean of the aligned
    rigid markers, refined over ``iters`` rounds. Returns the stabilised capture and each frame's (R, t).
    """
    return _stabilise(capture, rigid, iters, inplace=False)


def _stabilise(
    capture: Capture, rigid: Sequence[str] | None, iters: int = 3, inplace: bool = False
) -> tuple[Capture, np.ndarray, np.ndarray]:
    """:func:`stabilise`, moving ``capture.frames`` themselves with ``inplace`` (a capture of the caller's own):
    the result then shares its frames."""
    frames = capture.frames
    idx = rigid_indices(capture.names, rigid) or list(range(capture.n_markers))
    n, B = len(frames), BLOCK_ROWS

    def rigid_block(s: int) -> tuple[np.ndarray, np.ndarray]:
        """The rigid markers of frames s..s+B, missing ones at 0, and their weights (0 where missing)."""
        P = frames[s : s + B, idx]
        ok = np.isfinite(P).all(axis=2)
        return np.where(ok[..., None], P, 0.0), ok.astype(np.float64)

    # the per-frame fits block by block, so that only (N, 3, 3) rotations are frame-sized (every marker is rigid
    # when none is named: a whole copy of the frames otherwise)
    valid = np.concatenate([np.isfinite(frames[s : s + B, idx]).all(axis=2) for s in range(0, n, B)])
    if (valid.sum(axis=1) < 3).any():
        bad = int(np.flatnonzero(valid.sum(axis=1) < 3)[0])
        raise ValueError(
            f"frame {bad} has fewer than 3 of the rigid markers needed to stabilise the head; fill gaps first "
            "or name other rigid markers"
        )
    seen = valid.sum(axis=0)
    total = np.zeros((len(idx), 3))
    for s in range(0, n, B):
        total += rigid_block(s)[0].sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        ref = total / seen[:, None]  # the mean of each rigid marker where seen
    R, t = np.empty((n, 3, 3)), np.empty((n, 3))
    for _ in range(iters):
        acc = np.zeros((len(idx), 3))
        for s in range(0, n, B):
            P0, w = rigid_block(s)
            R[s : s + B], t[s : s + B] = kabsch(P0, np.broadcast_to(ref, P0.shape), w)
            aligned = np.einsum("nij,nmj->nmi", R[s : s + B], P0) + t[s : s + B, None, :]
            acc += (aligned * w[..., None]).sum(axis=0)
        new_ref = acc / np.maximum(seen, 1)[:, None]
        if np.allclose(new_ref, ref, atol=1e-9):
            break
        ref = new_ref
    # every frame moved block by block: the only frame-sized array is the result (the input itself with inplace)
    out = frames if inplace else np.empty_like(frames)
    for s in range(0, n, B):
        block = np.einsum("nij,nmj->nmi", R[s : s + B], frames[s : s + B])
        block += t[s : s + B, None, :]
        out[s : s + B] = block
    result = capture.copy(frames=out)
    result.meta["stabilised_on"] = [capture.names[i] for i in idx]
    return result, R, t


@dataclass
class CleanResult:
    """A capture ready for PCA and what was done to it."""

    capture: Capture
    fill: FillReport
    stabilised_on: list[str]


def clean(
    capture: Capture,
    fill: bool = True,
    stabilise_head: bool = True,
    rigid: Sequence[str] | None = None,
    max_interp_gap: int | None = None,
) -> CleanResult:
    """The default pipeline: short gaps by interpolation, head stabilisation, then long gaps by PCA.

    Long gaps are imputed after stabilisation, since PCA predicts a marker from the others far better once head
    motion is gone. Frames with too few rigid markers are given their interpolated values before alignment.
    """
    work = capture
    report = FillReport(n_frames=capture.n_frames, n_markers=capture.n_markers)
    if fill and capture.missing.any():
        # pass 1: everything short in time, so the head fit sees as many markers as possible
        work, report = fill_gaps(capture, max_interp_gap=max_interp_gap)
        if stabilise_head:
            # redo with only the cubic fills kept, so that PCA imputation runs on the stabilised frames
            pca_mask = np.zeros(capture.missing.shape, dtype=bool)
            for g in report.gaps:
                if g.method == "pca":
                    pca_mask[g.start : g.start + g.length, capture.index(g.marker)] = True
            # pass 1's frames are this function's own: masked, aligned and refilled in place, so the cleaning
            # holds one copy of the frames besides the caller's
            frames = work.frames
            idx = rigid_indices(capture.names, rigid) or list(range(capture.n_markers))
            # frames with too few rigid markers left keep their imputed values for the alignment
            few = (~work.missing[:, idx] & ~pca_mask[:, idx]).sum(axis=1) < 3
            pca_mask[few] = False
            frames[pca_mask] = np.nan
            partly = capture.copy(frames=frames)
            del work, frames
            stab, R, t = _stabilise(partly, rigid, inplace=True)
            del partly
            refilled, _ = _fill_gaps(stab, max_interp_gap=0, pca_rank=None, inplace=True)
            work = refilled
            stabilise_head = False
            stabilised_on = stab.meta["stabilised_on"]
            work.meta["stabilised_on"] = stabilised_on
    if stabilise_head:
        work, _, _ = stabilise(work, rigid)
    work.meta["fill"] = report.summary()
    return CleanResult(work, report, list(work.meta.get("stabilised_on", [])))
