"""The PCA face model: a mean face, orthonormal components and their standard deviations.

A face is ``V = f + sum_i c_i s_i e_i``. The paper writes the weights against the eigenvalue itself; we weight each
eigenvector by the square root of its eigenvalue, the component's standard deviation ``s_i``, so that a coefficient
``c_i`` is measured in units of sigma: ``c = 1`` is one standard deviation of the captured motion, and the valid
space (per-component limits and a Mahalanobis limit) is a box and a ball in those units.
"""

from __future__ import annotations

import hashlib
import json
import math
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from threadpoolctl import ThreadpoolController

from puppet.errors import FacepuppetError

FORMAT_VERSION = 1
"""Version of the ``.npz`` layout written by :meth:`FaceModel.save`; files from a newer version are refused."""

Solver = Literal["auto", "covariance", "gram", "svd", "randomized"]

DEFAULT_LIMIT = 3.0
"""Default per-component limit, in sigma."""


class ModelError(FacepuppetError, ValueError):
    """A face model could not be fitted, loaded or used; the message says why and what to do."""


_CONTROLLER: ThreadpoolController | None = None


def _one_blas_thread():
    """A context limiting BLAS to one thread, through a cached controller (threadpool_limits() rescans every
    loaded library, about 0.8 ms: more than a small fit). Small matrices run 2-3x faster on one thread."""
    global _CONTROLLER
    if _CONTROLLER is None:
        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")


def chi_quantile(k: int, p: float = 0.9973) -> float:
    """Radius of the ball holding fraction ``p`` of a k-dimensional standard normal (the 3-sigma analogue): the
    square root of the chi-square quantile, ``2 P^-1(k/2, p)`` (scipy.special's inverse regularised gamma, the same
    numbers as ``scipy.stats.chi2.ppf`` without the second scipy.stats takes to import)."""
    from scipy.special import gammaincinv

    return float(np.sqrt(2.0 * gammaincinv(k / 2.0, p)))


def clamp_list(c: list[float], limits: list[float], max_norm: float) -> list[float]:
    """:meth:`FaceModel.clamp` of one (k,) frame as plain floats: each value inside +-limits, then the whole
    inside ``max_norm``. The same operations in the same order; the squared norm is summed in order, where
    BLAS may pair the terms differently, so the two agree to rounding."""
    out = []
    put = out.append
    n2 = 0.0
    for v, m in zip(c, limits, strict=True):
        if v < -m:
            v = -m
        if v > m:
            v = m
        n2 += v * v
        put(v)
    if n2 > max_norm * max_norm:
        f = max_norm / math.sqrt(n2)
        out = [v * f for v in out]
    return out


def _flip_signs(components: np.ndarray) -> np.ndarray:
    """Make each row's largest-magnitude entry positive, so that a fit is deterministic whatever the solver."""
    idx = np.argmax(np.abs(components), axis=1)
    signs = np.sign(components[np.arange(len(components)), idx])
    signs[signs == 0] = 1.0
    return components * signs[:, None]


def _choose_k(variances: np.ndarray, total: float, variance: float) -> int:
    ratio = np.cumsum(variances) / total if total > 0 else np.ones_like(variances)
    return int(min(len(variances), np.searchsorted(ratio, variance - 1e-12) + 1))


def _solve_covariance(Xc: np.ndarray, k: int | None) -> tuple[np.ndarray, np.ndarray]:
    n = Xc.shape[0]
    cov = Xc.T @ Xc
    cov /= n - 1
    var, comps = _solve_covariance_matrix(cov)
    return (var, comps) if k is None else (var[:k], comps[:k])


def _solve_covariance_matrix(cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w, v = np.linalg.eigh(cov)
    order = np.argsort(w)[::-1]
    w, v = w[order], v[:, order]
    return np.clip(w, 0.0, None), v.T


def _solve_gram(Xc: np.ndarray, k: int | None) -> tuple[np.ndarray, np.ndarray]:
    import scipy.linalg

    n = Xc.shape[0]
    gram = Xc @ Xc.T
    if k is not None and k < n:
        w, u = scipy.linalg.eigh(gram, subset_by_index=(n - k, n - 1), driver="evr", overwrite_a=True)
    else:
        w, u = scipy.linalg.eigh(gram, overwrite_a=True)
    order = np.argsort(w)[::-1]
    w, u = np.clip(w[order], 0.0, None), u[:, order]
    keep = w > w[0] * 1e-12 if len(w) else w > 0
    w, u = w[keep], u[:, keep]
    comps = (u.T @ Xc) / np.sqrt(w)[:, None]
    return w / (n - 1), comps


def _solve_svd(Xc: np.ndarray, k: int | None) -> tuple[np.ndarray, np.ndarray]:
    n = Xc.shape[0]
    _, s, vt = np.linalg.svd(Xc, full_matrices=False)
    if k is not None:
        s, vt = s[:k], vt[:k]
    return s**2 / (n - 1), vt


def _solve_randomized(
    Xc: np.ndarray, k: int, oversample: int = 10, power_iters: int = 10, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Halko, Martinsson and Tropp's randomized range finder with power iterations, run until converged.

    Each iteration is two passes over ``Xc`` and one QR of the (n, l) block, and ends with a free check: the
    residual of the k Ritz triplets over the gap to the next Ritz value (Wedin's bound) bounds the largest
    principal angle to the exact top-k subspace; the loop stops once that is under 1e-4 rad, or after
    ``power_iters`` iterations.
    """
    import scipy.linalg

    n, d = Xc.shape
    rng = np.random.default_rng(seed)
    ell = min(k + oversample, n, d)
    # blocks are kept as (l, .) rows so that every product is a row-major block times Xc or Xc.T (BLAS runs
    # ``q.T @ Xc`` twice as fast as ``Xc.T @ q`` on a C-ordered Xc)
    q, _ = np.linalg.qr((rng.standard_normal((ell, d)) @ Xc.T).T)
    for it in range(power_iters + 1):
        b = q.T @ Xc  # (l, d): Xc projected on span(q); its SVD is the Rayleigh-Ritz step
        w, u = np.linalg.eigh(b @ b.T)
        w, u = np.clip(w[::-1], 0.0, None), u[:, ::-1]
        s = np.sqrt(w)
        if it == power_iters or s[k - 1] <= 1e-12 * s[0]:
            break
        y = (b @ Xc.T).T  # (n, l) = Xc Xc^T q: the next range, and Xc v_i = y u_i / s_i for the check
        uk = u[:, :k]
        resid = np.linalg.norm((y @ uk) / s[:k] - q @ (uk * s[:k]))
        if resid < 1e-4 * (s[k - 1] - (s[k] if k < ell else 0.0)):
            break
        q, _ = np.linalg.qr(y)
    if s[k - 1] <= 1e-4 * s[0]:  # the Gram route below loses ~eps * (s_0 / s_k)^2; take the SVD instead
        _, s, vt = np.linalg.svd(b, full_matrices=False)
        return s[:k] ** 2 / (n - 1), vt[:k]
    vt = (u[:, :k].T @ b) / s[:k, None]
    vt = scipy.linalg.solve_triangular(np.linalg.cholesky(vt @ vt.T), vt, lower=True)  # rows orthonormal to eps
    return w[:k] / (n - 1), vt


def pick_solver(n: int, d: int, k: int | None) -> str:
    """The solver ``fit`` uses for an (n, d) matrix: covariance eigh for small d, else Gram, SVD or randomized."""
    if d <= 1024 and d <= 4 * n:
        return "covariance"
    if k is not None and k <= min(n, d) // 8 and n * d >= 2_000_000:
        return "randomized"
    return "gram" if d > n else "svd"


@dataclass
class FaceModel:
    """A fitted PCA face: ``mean`` (D,), ``components`` (k, D) orthonormal rows, ``stddev`` (k,) in the data's
    units, ``explained_variance_ratio`` (k,), the valid space (``limits`` in sigma per component and
    ``max_norm``, the Mahalanobis radius), and ``metadata`` (names, links, rate, units, source and its hash).

    A model fitted on a rig's geometry also holds the same components as rig weights: ``rig_mean`` (R,) and
    ``rig_components`` (k, R), so that ``rig_mean + c @ rig_components`` are the rig weights of the face ``c``
    (``metadata["rig"]`` names the rig and its R shapes). A face may carry its own colours, ``albedo`` (V, 3)
    uint8 per vertex (the fox's fur, its black nose), which the renderer uses in place of its part materials."""

    mean: np.ndarray
    components: np.ndarray
    stddev: np.ndarray
    explained_variance_ratio: np.ndarray
    metadata: dict = field(default_factory=dict)
    limits: np.ndarray | None = None
    max_norm: float | None = None
    rig_mean: np.ndarray | None = None
    rig_components: np.ndarray | None = None
    albedo: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.mean = np.asarray(self.mean, dtype=np.float64).ravel()
        self.components = np.atleast_2d(np.asarray(self.components, dtype=np.float64))
        self.stddev = np.asarray(self.stddev, dtype=np.float64).ravel()
        self.explained_variance_ratio = np.asarray(self.explained_variance_ratio, dtype=np.float64).ravel()
        k, d = self.components.shape
        if self.mean.shape != (d,):
            raise ModelError(f"mean has {self.mean.size} values for components of dimension {d}")
        if self.stddev.shape != (k,) or self.explained_variance_ratio.shape != (k,):
            raise ModelError(f"stddev and explained_variance_ratio must have {k} values, one per component")
        if self.limits is None:
            self.limits = np.full(k, DEFAULT_LIMIT)
        self.limits = np.broadcast_to(np.asarray(self.limits, dtype=np.float64), (k,)).copy()
        if self.max_norm is None:
            self.max_norm = chi_quantile(k) if k else 0.0
        self.max_norm = float(self.max_norm)
        if (self.rig_mean is None) != (self.rig_components is None):
            raise ModelError("a rig model needs both rig_mean and rig_components")
        if self.rig_mean is not None:
            self.rig_mean = np.asarray(self.rig_mean, dtype=np.float64).ravel()
            self.rig_components = np.atleast_2d(np.asarray(self.rig_components, dtype=np.float64))
            if self.rig_components.shape != (k, self.rig_mean.size):
                raise ModelError(
                    f"rig_components must be (k, R) = ({k}, {self.rig_mean.size}), got {self.rig_components.shape}"
                )
        if self.albedo is not None:
            self.albedo = np.asarray(self.albedo, dtype=np.uint8)
            if self.albedo.shape != (d // 3, 3):
                raise ModelError(f"albedo must be (V, 3) = ({d // 3}, 3) colours, got {self.albedo.shape}")
        self._bases: dict[np.dtype, np.ndarray] = {}
        self._proj: tuple[np.ndarray, np.ndarray] | None = None

    # ------------------------------------------------------------------ shape
    @property
    def k(self) -> int:
        """Number of components kept."""
        return int(self.components.shape[0])

    @property
    def dim(self) -> int:
        """D, the number of values in a face (3 per marker)."""
        return int(self.components.shape[1])

    @property
    def has_rig(self) -> bool:
        """Whether the components are also held as rig weights (a model fitted on a rig's geometry)."""
        return self.rig_mean is not None

    @property
    def rig_names(self) -> list[str]:
        """The rig's shape names, in the order of ``rig_mean`` (empty without a rig)."""
        return list((self.metadata.get("rig") or {}).get("shapes") or [])

    def rig_weights(self, c: np.ndarray, clip: bool = True) -> np.ndarray:
        """The rig weights of the face with coefficients ``c`` (k,) or (B, k): ``rig_mean + c @ rig_components``,
        clipped to [0, 1] (the range a blendshape character takes) unless ``clip`` is False."""
        if self.rig_mean is None:
            raise ModelError("this model has no rig weights: fit it from a rig capture (an ARKit capture)")
        w = self.rig_mean + np.asarray(c, dtype=np.float64) @ self.rig_components
        return np.clip(w, 0.0, 1.0) if clip else w

    @property
    def names(self) -> list[str]:
        """Marker names from the metadata (M1.. when the model carries none)."""
        names = self.metadata.get("names")
        return list(names) if names else [f"M{i + 1}" for i in range(self.dim // 3)]

    # ------------------------------------------------------------------ fitting
    @classmethod
    def fit(
        cls,
        X: np.ndarray,
        k: int | None = None,
        variance: float = 0.99,
        solver: Solver = "auto",
        metadata: dict | None = None,
    ) -> FaceModel:
        """Fit a model to an (N, D) matrix of complete frames.

        ``k`` fixes the number of components; otherwise the fewest that explain ``variance`` of the total are
        kept. ``solver`` ``"auto"`` picks by shape (:func:`pick_solver`); every solver gives the same subspace.
        """
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2:
            raise ModelError(f"fit expects an (N, D) matrix, got shape {X.shape}")
        n, d = X.shape
        if n < 2:
            raise ModelError(f"need at least 2 frames to fit a model, got {n}")
        if not np.isfinite(X).all():
            raise ModelError("frames contain NaN or infinite values; fill gaps first (puppet.clean.fill_gaps)")
        if k is not None and not 1 <= k <= min(n - 1, d):
            raise ModelError(f"k={k} is out of range: choose 1..{min(n - 1, d)} for {n} frames of {d} values")
        if k is None and not 0 < variance <= 1:
            raise ModelError(f"variance fraction must be in (0, 1], got {variance}")
        mean = X.mean(axis=0)
        chosen = pick_solver(n, d, k) if solver == "auto" else solver
        small = n * d <= 400_000
        with _one_blas_thread() if small else nullcontext():
            if chosen == "covariance":
                # the covariance from X itself (X'X - n m m'), with no centred copy of the data; its trace is the
                # total variance
                cov = X.T @ X
                cov -= n * np.outer(mean, mean)
                cov /= n - 1
                total = float(np.trace(cov))
                var, comps = _solve_covariance_matrix(cov)
            elif chosen in ("gram", "svd", "randomized"):
                Xc = X - mean
                total = float(np.einsum("ij,ij->", Xc, Xc) / (n - 1))
                if chosen == "gram":
                    var, comps = _solve_gram(Xc, k)
                elif chosen == "svd":
                    var, comps = _solve_svd(Xc, k)
                elif k is None:
                    var, comps = cls._randomized_to_fraction(Xc, total, variance)
                else:
                    var, comps = _solve_randomized(Xc, k)
            else:
                raise ModelError(f"unknown solver {solver!r}: use auto, covariance, gram, svd or randomized")
        rank = min(n - 1, d)
        var, comps = var[:rank], comps[:rank]
        if k is None:
            k = _choose_k(var, total, variance)
        var, comps = var[:k], comps[:k]
        comps = _flip_signs(comps)
        ratio = var / total if total > 0 else np.zeros_like(var)
        meta = dict(metadata or {})
        meta.setdefault("solver", chosen)
        meta.setdefault("n_frames", n)
        return cls(mean, comps, np.sqrt(var), ratio, meta)

    @staticmethod
    def _randomized_to_fraction(Xc: np.ndarray, total: float, variance: float) -> tuple[np.ndarray, np.ndarray]:
        n, d = Xc.shape
        k = 32
        while True:
            var, comps = _solve_randomized(Xc, min(k, n, d))
            if var.sum() >= variance * total or k >= min(n, d) // 4:
                break
            k *= 2
        if var.sum() < variance * total:
            return _solve_gram(Xc, None) if d > n else _solve_svd(Xc, None)
        return var, comps

    # ------------------------------------------------------------------ run time
    def basis(self, dtype: np.dtype | type = np.float32) -> np.ndarray:
        """The (k + 1, D) run-time basis: rows ``s_i e_i``, then the mean, so ``[c, 1] @ basis`` is a face."""
        dt = np.dtype(dtype)
        b = self._bases.get(dt)
        if b is None:
            b = np.empty((self.k + 1, self.dim), dtype=dt)
            b[: self.k] = self.components * self.stddev[:, None]
            b[self.k] = self.mean
            self._bases[dt] = b
        return b

    def reconstruct(
        self, c: np.ndarray, out: np.ndarray | None = None, dtype: np.dtype | type = np.float32
    ) -> np.ndarray:
        """Faces from coefficients in sigma: ``c`` (k,) gives (D,), ``c`` (B, k) gives (B, D).

        Float32 by default, as the frame loop and the GPU use it; pass ``dtype=np.float64`` for exact work and
        ``out`` (a preallocated array of the result's shape and dtype) to write with no allocation.
        """
        basis = self.basis(dtype)
        c = np.asarray(c)
        if c.shape[-1] != self.k:
            raise ModelError(f"expected {self.k} coefficients, got {c.shape[-1]}")
        aug = np.empty(c.shape[:-1] + (self.k + 1,), dtype=basis.dtype)
        aug[..., : self.k] = c
        aug[..., self.k] = 1.0
        if out is None:
            return aug @ basis
        return np.matmul(aug, basis, out=out)

    def markers(self, c: np.ndarray, dtype: np.dtype | type = np.float64) -> np.ndarray:
        """One face as (M, 3) marker positions (or (B, M, 3) for a batch)."""
        v = self.reconstruct(c, dtype=dtype)
        return v.reshape(v.shape[:-1] + (-1, 3))

    def project(self, V: np.ndarray) -> np.ndarray:
        """Coefficients in sigma of faces ``V`` ((D,) or (B, D)): the least-squares fit in the model's space."""
        if self._proj is None:
            p = self.components / self.stddev[:, None]
            self._proj = (p, p @ self.mean)
        p, pm = self._proj
        V = np.asarray(V, dtype=np.float64)
        if V.shape[-1] != self.dim:
            raise ModelError(f"expected faces of {self.dim} values, got {V.shape[-1]}")
        return V @ p.T - pm

    def clamp(self, c: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Bring coefficients into the valid space: each inside +-limits, then the whole inside ``max_norm``.

        The radial step only shrinks, so the per-component limits still hold after it. Works on (k,) or (B, k).
        """
        c = np.asarray(c)
        if c.ndim == 1:  # the frame loop's case: a few small operations, no einsum
            out = np.minimum(np.maximum(c, -self.limits, out=out), self.limits, out=out)
            n2 = float(out.dot(out))
            if n2 > self.max_norm * self.max_norm:
                out *= self.max_norm / np.sqrt(n2)
            return out
        out = np.clip(c, -self.limits, self.limits, out=out)
        norm = np.sqrt(np.einsum("...i,...i->...", out, out))
        scale = np.where(norm > self.max_norm, self.max_norm / np.maximum(norm, 1e-300), 1.0)
        out *= scale[..., None]
        return out

    def clamp_values(self, c: list[float]) -> list[float]:
        """:meth:`clamp` for one frame held as a list of floats (the engine's scalar path, where a numpy call
        costs more than the whole clamp): the same limits and operations, equal to rounding."""
        return clamp_list(c, self.limits.tolist(), self.max_norm)

    def in_valid_space(self, c: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """True where coefficients lie inside the per-component limits and the Mahalanobis limit."""
        c = np.asarray(c)
        box = np.all(np.abs(c) <= self.limits + tol, axis=-1)
        return box & (np.linalg.norm(c, axis=-1) <= self.max_norm + tol)

    def set_limits(self, limits: float | np.ndarray | None = None, max_norm: float | None = None) -> None:
        """Change the valid space: per-component limits in sigma and the Mahalanobis radius."""
        if limits is not None:
            self.limits = np.broadcast_to(np.asarray(limits, dtype=np.float64), (self.k,)).copy()
        if max_norm is not None:
            self.max_norm = float(max_norm)

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> None:
        """Write the model as a versioned ``.npz`` (arrays plus a JSON ``metadata`` string; no pickles)."""
        meta = dict(self.metadata)
        meta["format_version"] = FORMAT_VERSION
        np.savez(
            path,
            format_version=np.array(FORMAT_VERSION),
            mean=self.mean,
            components=self.components,
            stddev=self.stddev,
            explained_variance_ratio=self.explained_variance_ratio,
            limits=self.limits,
            max_norm=np.array(self.max_norm),
            metadata=np.array(json.dumps(meta, sort_keys=True)),
            **self._rig_arrays(),
        )

    @classmethod
    def load(cls, path: str | Path, what: str = "model", orthonormal: bool = False) -> FaceModel:
        """Read a model written by :meth:`save`, checked completely before it is used: a regular file, a zip of
        ``.npy`` members whose headers fit their sizes (checked before anything is allocated), every array present
        with the right shape and dtype and finite, positive ``stddev``, ``limits`` and ``max_norm``, orthonormal
        components (a model; a new face's are edited), a JSON object for metadata, consistent rig arrays. Any
        failure is one ModelError naming the file and the array. ``what`` names the file (``"face"``);
        ``orthonormal`` also checks the components (a user's ``--model``: a face from the editor is not)."""
        import zipfile
        import zlib

        from puppet.errors import check_user_file

        path = Path(path)
        shipped = ""
        if what in ("face", "model"):
            from puppet.resources import shipped_names

            shipped = ", ".join(shipped_names(what))
        fix = f"give a path, or a shipped {what}: {shipped}" if shipped else None
        check_user_file(path, what, kind=ModelError, missing=f"no such {what} file" + (f"; {fix}" if fix else ""))

        def bad(message: str, key: str | None = None, fix: str | None = None) -> ModelError:
            where = f"{key}: " if key else ""
            fix = fix or f"save it again with facepuppet (analyze -o) or give another {what}"
            return ModelError(f"{path}: {where}{message}; {fix}")

        try:
            with zipfile.ZipFile(path) as zf:
                _check_npz_headers(zf, bad)
        except ModelError:
            raise
        except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError, zlib.error) as exc:
            raise bad(f"not a facepuppet {what} file (.npz): {_one_line(exc)}") from None
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {key: data[key] for key in data.files}
        except ModelError:
            raise
        except Exception as exc:  # noqa: BLE001 - whatever a damaged archive raises (zlib, EOF, CRC, bad header)
            raise bad(f"not a facepuppet {what} file (.npz), or damaged: {_one_line(exc)}") from None
        return cls._from_arrays(arrays, what, bad, orthonormal)

    @classmethod
    def _from_arrays(cls, a: dict[str, np.ndarray], what: str, bad, orthonormal: bool = False) -> FaceModel:
        """The model held by a loaded ``.npz``'s arrays, each checked (see :meth:`load`)."""

        def scalar(key: str, kinds: str) -> np.ndarray:
            v = a[key]
            if v.shape != () or v.dtype.kind not in kinds:
                raise bad(f"must be a single {'integer' if kinds == 'iu' else 'number'}, got {_desc(v)}", key)
            return v

        version = int(scalar("format_version", "iu")) if "format_version" in a else 1
        if version > FORMAT_VERSION:
            raise bad(
                f"written by model format version {version}, but this facepuppet reads up to version "
                f"{FORMAT_VERSION}",
                fix="upgrade facepuppet to open it",
            )
        need = ["mean", "components", "stddev", "explained_variance_ratio"]
        missing = [key for key in need if key not in a]
        if missing:
            raise bad(f"not a facepuppet {what}: missing {', '.join(missing)}")

        def floats(key: str, shape: tuple, finite: bool = True) -> np.ndarray:
            v = a[key]
            if v.dtype.kind not in "fiu" or v.shape != shape:
                want = "x".join(str(n) for n in shape) or "a single"
                raise bad(f"must be {want} numbers, got {_desc(v)}", key)
            v = v.astype(np.float64)
            if finite and not np.isfinite(v).all():
                raise bad("holds NaN or infinite values", key)
            return v

        comps = a["components"]
        if comps.ndim != 2 or comps.shape[0] < 1 or comps.shape[1] < 3 or comps.shape[1] % 3:
            raise bad(
                f"must be (k, D) numbers with k >= 1 and D a multiple of 3, got {_desc(comps)}", "components"
            )
        k, d = comps.shape
        comps = floats("components", (k, d))
        mean = floats("mean", (d,))
        stddev = floats("stddev", (k,))
        if not (stddev > 0).all():
            raise bad("must be positive (each component's standard deviation)", "stddev")
        ratio = floats("explained_variance_ratio", (k,))
        if not ((ratio >= 0) & (ratio <= 1 + 1e-6)).all():
            raise bad("must be fractions in [0, 1]", "explained_variance_ratio")
        if orthonormal:
            err = float(np.abs(comps @ comps.T - np.eye(k)).max())
            if err > 1e-3:
                raise bad(f"the components are not orthonormal (off by {err:.3g})", "components")
        limits = None
        if "limits" in a:
            limits = floats("limits", a["limits"].shape if a["limits"].shape in ((), (k,)) else (k,))
            if not (limits > 0).all():
                raise bad("must be positive (sigma)", "limits")
        max_norm = None
        if "max_norm" in a:
            max_norm = float(floats("max_norm", ()))
            if not max_norm > 0:
                raise bad(f"must be positive (sigma), got {max_norm:g}", "max_norm")
        meta: dict = {}
        if "metadata" in a:
            m = a["metadata"]
            if m.shape != () or m.dtype.kind != "U":
                raise bad(f"must be a JSON text, got {_desc(m)}", "metadata")
            try:
                meta = json.loads(str(m))
            except (json.JSONDecodeError, RecursionError) as exc:
                raise bad(f"not valid JSON: {_one_line(exc)}", "metadata") from None
            if not isinstance(meta, dict):
                raise bad(f"must be a JSON object, got {type(meta).__name__}", "metadata")
        if ("rig_mean" in a) != ("rig_components" in a):
            raise bad("a rig model needs both rig_mean and rig_components")
        rig_mean = rig_comps = None
        if "rig_mean" in a:
            rm = a["rig_mean"]
            if rm.ndim != 1 or rm.size < 1:
                raise bad(f"must be R numbers, got {_desc(rm)}", "rig_mean")
            rig_mean = floats("rig_mean", rm.shape)
            rig_comps = floats("rig_components", (k, rm.size))
            shapes = (meta.get("rig") or {}).get("shapes") if isinstance(meta.get("rig"), dict) else None
            if shapes is not None and (
                not isinstance(shapes, list)
                or len(shapes) != rm.size
                or not all(isinstance(x, str) for x in shapes)
            ):
                raise bad(f"rig.shapes must name the {rm.size} rig shapes", "metadata")
        albedo = None
        if "albedo" in a:
            al = a["albedo"]
            if (
                al.shape != (d // 3, 3)
                or al.dtype.kind not in "iu"
                or (al.size and (al.min() < 0 or al.max() > 255))
            ):
                raise bad(f"must be ({d // 3}, 3) colours 0..255, got {_desc(al)}", "albedo")
            albedo = al
        names = meta.get("names")
        if names is not None and (
            not isinstance(names, list) or len(names) != d // 3 or not all(isinstance(x, str) for x in names)
        ):
            raise bad(f"names must be {d // 3} marker names", "metadata")
        try:
            return cls(mean, comps, stddev, ratio, meta, limits, max_norm, rig_mean, rig_comps, albedo)
        except ModelError as exc:
            raise bad(str(exc)) from None

    def _rig_arrays(self) -> dict[str, np.ndarray]:
        out = {} if self.albedo is None else {"albedo": self.albedo}
        if self.rig_mean is not None:
            out.update(rig_mean=self.rig_mean, rig_components=self.rig_components)
        return out

    def hash(self) -> str:
        """SHA-256 of the model's arrays, so a take can say which face it was made with."""
        h = hashlib.sha256()
        for arr in (self.mean, self.components, self.stddev):
            h.update(np.ascontiguousarray(arr, dtype=np.float64).tobytes())
        return h.hexdigest()


MAX_ARRAY_BYTES = 1 << 32
"""The largest array a model file may hold (4 GiB): beyond it, a header is refused before anything is allocated."""


def _desc(v: np.ndarray) -> str:
    return f"shape {v.shape} of {v.dtype}"


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _check_npz_headers(zf, bad) -> None:
    """Refuse an ``.npz`` whose members are not ``.npy`` arrays, hold objects (pickles), or whose headers claim
    more bytes than the member holds (or than :data:`MAX_ARRAY_BYTES`): read from the headers alone."""
    from numpy.lib import format as npformat

    infos = zf.infolist()
    if not infos:
        raise bad("an empty archive, not a facepuppet model (.npz)")
    for info in infos:
        key = info.filename.removesuffix(".npy")
        if not info.filename.endswith(".npy"):
            raise bad(f"the archive holds {info.filename!r}, not an array (.npy)")
        with zf.open(info) as fh:
            version = npformat.read_magic(fh)
            if version == (1, 0):
                shape, fortran, dtype = npformat.read_array_header_1_0(fh, max_header_size=10_000)
            elif version in ((2, 0), (3, 0)):
                shape, fortran, dtype = npformat.read_array_header_2_0(fh, max_header_size=10_000)
            else:
                raise bad(f"unknown .npy version {version}", key)
            header = fh.tell()
        if dtype.hasobject:
            raise bad("holds Python objects (a pickle), which facepuppet never loads", key)
        count = 1
        for n in shape:
            count *= int(n)
        nbytes = count * dtype.itemsize
        if nbytes > MAX_ARRAY_BYTES or nbytes > info.file_size - header:
            raise bad(
                f"the header claims {shape} of {dtype} ({nbytes} bytes) but the file holds "
                f"{max(info.file_size - header, 0)}: truncated or damaged",
                key,
            )


def file_hash(path: str | Path) -> str:
    """SHA-256 of a file's bytes, recorded in a model's metadata to say which capture it came from."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
