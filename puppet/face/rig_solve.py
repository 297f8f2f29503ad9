"""Solving marker and landmark captures onto the face rig: per frame, a head pose and the rig's weights in [0, 1].

A :class:`RigSolver` is made once per correspondence (capture marker name -> rig vertex): it keeps the rig's
basis at those vertices, ``A`` (3M x R), its normal matrix ``A^T A`` and the neutral there. :meth:`RigSolver.solve`
then takes a :class:`~puppet.capture.capture.Capture` to a :class:`SolveResult`:

1. One scale for the whole capture (rig units per capture unit: the capture may be in mm, or in pixels for
   landmarks tracked in video): a similarity from the per-marker median frame onto the rig's neutral markers,
   refined by solving up to :data:`SCALE_FRAMES` frames with a free scale and taking the median.
2. Per frame: a first alignment of the scaled frame onto the neutral markers (Kabsch, weighted towards the
   markers that no expression moves much, corrected as the previous frame's solve corrected its own), then
   Gauss-Newton on the joint problem ``min over R, t, w of |s R p + t - (n + A w)|^2 + lambda |w|^2`` with
   ``0 <= w <= 1``: each step linearises the rotation, eliminates the six pose unknowns in closed form (they only
   project a rigid motion out of ``A``, a rank-6 change of the precomputed normal matrix) and solves the
   remaining box-bounded least squares for ``w`` with an active-set method (:func:`box_qp`), warm-started from
   the last step or frame. Markers missing in a frame (NaN) drop out of that frame's system; a frame left with
   fewer than 4 has no answer (NaN).

The Tikhonov term ``lambda |w|^2`` (rig units squared) follows the capture's own noise: before the solve, a pilot
solve of up to :data:`SCALE_FRAMES` frames at the ceiling :data:`REGULARISATION` measures the mean squared residual
per coordinate, and lambda is that variance (a unit weight costs as much as one coordinate's noise: the MAP
estimate under a prior of unit spread on each weight), clipped to [:data:`REGULARISATION_FLOOR`,
:data:`REGULARISATION`]. A capture the rig explains to a micrometre (an optical capture of a rig-driven face, a
synthetic one) is then solved almost exactly, so shapes the markers see only faintly or nearly as other shapes do
still come back; a noisy one (landmarks tracked in video, a face unlike the rig's) keeps the ceiling, which costs a
unit weight as much as a 0.1 mm error: negligible for a shape that moves the markers by millimetres, but it
settles shapes the markers barely see (or do not see at all: their weight stays 0) and keeps near-duplicate shapes
from fighting with large opposite weights. A ``regularisation`` given to :class:`RigSolver` is used as it is.

What a marker set can tell apart is limited: a shape that moves none of the markers (the pupils) cannot be
recovered at all; one that moves them by a fraction of a millimetre (the eye-look shapes, which move only the
lids) or nearly as other shapes do (cheekRaiser and cheekSquint move the cheek markers almost alike) is recovered
poorly, or only in sum. :meth:`RigSolver.observability` measures it per shape.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.lapack import dposv

from puppet.capture.capture import Capture
from puppet.capture.clean import kabsch
from puppet.capture.layout import DEFAULT_LAYOUT
from puppet.capture.weights import WeightCapture
from puppet.face.rig import FaceRig, RigError, load_rig

REGULARISATION = 1e-4
"""The most Tikhonov weight lambda (rig units squared: cm^2 for the ICT head) that the noise-following choice
takes: a unit weight costs as much as a 0.1 mm error in one coordinate of one marker."""

REGULARISATION_FLOOR = 1e-9
"""The least lambda the noise-following choice takes (a capture with no noise at all): keeps the reduced normal
matrix positive definite where a shape moves no marker."""

SCALE_FRAMES = 32
"""Frames (spread evenly over the capture) solved with a free scale to fix the capture's one scale."""

GAUSS_NEWTON_STEPS = 6
"""Most Gauss-Newton steps of the joint pose and weight solve per frame (it stops sooner once the pose settles)."""

RIGID_MOTION = 0.1
"""A marker's motion over all the shapes (root sum of squares, rig units) at which its pull on a frame's first,
rigid alignment has halved."""

STOP = 3e-2
"""A frame's Gauss-Newton steps stop once a pose step moves no marker by more than this (mm); what is left is of
the order of that step squared for a frame the rig fits exactly, a small fraction of it otherwise (about the
residual over the head's size: under a tenth)."""

_MM_PER = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
_EYE3 = np.eye(3)
_SKEW_BASIS = np.array(
    [[[0, 0, 0], [0, 0, -1], [0, 1, 0]], [[0, 0, 1], [0, 0, 0], [-1, 0, 0]], [[0, -1, 0], [1, 0, 0], [0, 0, 0]]],
    float,
)
"""[e_k]x for the three axes: [v]x = sum over k of v_k [e_k]x."""


def _skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix [v]x of a 3-vector."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _rodrigues(w: list[float]) -> np.ndarray:
    """The rotation matrix of a rotation vector (scalar arithmetic: this runs a few times a frame)."""
    x, y, z = w
    theta = math.sqrt(x * x + y * y + z * z)
    if theta < 1e-12:
        a, b = 1.0, 0.5
    else:
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / (theta * theta)
    return np.array(
        [
            [1.0 - b * (y * y + z * z), b * x * y - a * z, b * x * z + a * y],
            [b * x * y + a * z, 1.0 - b * (x * x + z * z), b * y * z - a * x],
            [b * x * z - a * y, b * y * z + a * x, 1.0 - b * (x * x + y * y)],
        ]
    )


def _inv_rotation_block(S: list[list[float]]) -> np.ndarray:
    """The inverse of ``trace(S) I - S`` (the rotation block of G^T G, S = v^T v) by its adjugate, in scalars."""
    tr = S[0][0] + S[1][1] + S[2][2]
    a, b, c = tr - S[0][0], -S[0][1], -S[0][2]
    e, f = tr - S[1][1], -S[1][2]
    i = tr - S[2][2]
    co0, co1, co2 = e * i - f * f, f * c - b * i, b * f - c * e
    det = a * co0 + b * co1 + c * co2
    return (
        np.array([[co0, co1, co2], [co1, a * i - c * c, c * b - a * f], [co2, b * c - a * f, a * e - b * b]]) / det
    )


def _spd_solve(H: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``H x = b`` for a symmetric positive definite H (LAPACK's Cholesky solve; LU if that fails)."""
    _, x, info = dposv(H, b)
    return x if info == 0 else np.linalg.solve(H, b)


def _primal_box_qp(H: np.ndarray, g: np.ndarray, x: np.ndarray, limit: int) -> tuple[np.ndarray, int]:
    """The primal active-set method for ``min x^T H x / 2 - g^T x`` on ``[0, 1]`` from a feasible ``x``: one
    bound leaves or joins the working set per step, so it terminates (the fallback of :func:`box_qp`)."""
    lower, upper = x <= 0.0, x >= 1.0
    free = ~(lower | upper)
    tol = 1e-12 * max(1.0, float(np.abs(g).max(initial=0.0)), float(H.diagonal().max(initial=0.0)))
    solves = 0
    while solves < limit:
        f = np.flatnonzero(free)
        if f.size:
            rhs = g[f] - H[f][:, upper].sum(axis=1)
            target = _spd_solve(H[f][:, f], rhs)
            solves += 1
            step = target - x[f]
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio = np.where(step < 0, -x[f] / step, np.where(step > 0, (1.0 - x[f]) / step, np.inf))
            k = int(np.argmin(ratio))
            if ratio[k] < 1.0:  # blocked: go as far as the box allows, hold the blocking weight at its bound
                x[f] = np.clip(x[f] + max(ratio[k], 0.0) * step, 0.0, 1.0)
                j, up = f[k], bool(step[k] > 0)
                x[j] = 1.0 if up else 0.0
                free[j], upper[j], lower[j] = False, up, not up
                continue
            x[f] = target
        push = np.where(lower, g - H @ x, np.where(upper, H @ x - g, 0.0))  # > 0: wants back into the box
        j = int(np.argmax(push))
        if push[j] <= tol:
            break
        free[j], lower[j], upper[j] = True, False, False
    return x, solves


def box_qp(
    H: np.ndarray, g: np.ndarray, x0: np.ndarray | None = None, max_iter: int = 12
) -> tuple[np.ndarray, int]:
    """Minimise ``x^T H x / 2 - g^T x`` over ``0 <= x <= 1`` for a symmetric positive definite H.

    A primal-dual active-set method (Hintermueller, Ito and Kunisch): guess which weights sit at 0 and at 1, solve
    for the rest, move every weight whose value or multiplier has the wrong sign, repeat; it usually ends in two
    or three solves, and in one from the last frame's answer (``x0``; without it, the clipped unconstrained
    minimiser is the first guess). The answer satisfies the KKT conditions exactly (to rounding). Should it not
    settle in ``max_iter`` rounds, the primal active-set method finishes from there. Returns the minimiser and
    the number of linear solves.
    """
    n = len(g)
    solves = 0
    if x0 is None:
        x = _spd_solve(H, g)
        solves += 1
    else:
        x = np.asarray(x0, dtype=np.float64)
    lower, upper = x <= 0.0, x >= 1.0
    tol = 1e-12 * (1.0 + float(np.abs(g).max(initial=0.0)) + float(H.trace()))
    for _ in range(max_iter):
        free = ~(lower | upper)
        x = upper.astype(np.float64)
        b = g - H[:, upper].sum(axis=1) if upper.any() else g
        f = np.flatnonzero(free)
        if f.size:
            x[f] = _spd_solve(H[f][:, f], b[f])
            solves += 1
        mu = g - H @ x  # minus the gradient: 0 on the free weights
        out_lo, out_hi = x < 0.0, x > 1.0
        wrong = (free & (out_lo | out_hi)) | (lower & (mu >= tol)) | (upper & (mu <= -tol))
        if not wrong.any():
            return x, solves
        lower = (free & out_lo) | (lower & (mu < tol))
        upper = (free & out_hi) | (upper & (mu > -tol))
    x, more = _primal_box_qp(H, g, np.clip(x, 0.0, 1.0), 10 * n + 20)
    return x, solves + more


@dataclass
class SolveResult:
    """A capture solved onto a rig.

    ``weights`` (N, R) in [0, 1] (NaN rows where a frame had too few markers), named by the rig's ``names``;
    ``markers`` the capture's solved marker names; ``residual_mm`` (N, M) each marker's distance from the fitted
    rig, in mm (NaN where missing); ``scale`` rig units per capture unit and per frame ``rotations`` (N, 3, 3) and
    ``translations`` (N, 3): the similarity ``rig ~ scale * R @ p + t`` that took the frame onto the rig.
    """

    weights: np.ndarray
    names: list[str]
    markers: list[str]
    residual_mm: np.ndarray
    scale: float
    rotations: np.ndarray
    translations: np.ndarray
    rate: float
    start_time: float = 0.0
    units: str = "mm"
    source: str | None = None
    solves: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.weights.shape[0])

    @property
    def mean_residual_mm(self) -> float:
        """The mean marker residual over every solved marker and frame, in mm."""
        r = self.residual_mm[np.isfinite(self.residual_mm)]
        return float(r.mean()) if r.size else float("nan")

    @property
    def times(self) -> np.ndarray:
        """Time of each frame in seconds, from ``start_time`` at the frame rate."""
        return self.start_time + np.arange(self.n_frames) / self.rate

    def column(self, name: str) -> np.ndarray:
        """One shape's weight over the frames."""
        try:
            return self.weights[:, self.names.index(name)]
        except ValueError:
            raise KeyError(f"no shape {name!r}; shapes are {', '.join(self.names)}") from None

    def to_weight_capture(self) -> WeightCapture:
        """The weights as a :class:`~puppet.capture.weights.WeightCapture` (named by the rig's shapes, at the
        capture's rate; times from the first frame, the capture's start in ``meta``)."""
        return WeightCapture(
            weights=self.weights.copy(),
            names=list(self.names),
            rate=self.rate,
            times=np.arange(self.n_frames) / self.rate,
            source=self.source,
            meta={
                "solved_from": self.source,
                "start_time": self.start_time,
                "markers": list(self.markers),
                "scale": self.scale,
                "mean_residual_mm": self.mean_residual_mm,
            },
        )


def capture_correspondence(rig: FaceRig, names: list[str], jaw_line: bool = False) -> dict[str, int]:
    """The rig vertices of a capture's markers, chosen by their names: the 39-marker layout's names, OpenFace's
    ``OF0`` .. ``OF67`` (iBUG order), landmark CSV's ``L0`` .. ``L67`` (68 points: iBUG) or ``L0`` .. ``L467``
    (MediaPipe FaceMesh, through the iBUG subset).

    For MediaPipe the jaw line (iBUG 0-16) is left out unless ``jaw_line``: the table's outline points are where a
    2-D annotation draws the jaw, and on the 3-D FaceMesh they lie 8 to 21 mm from the rig's jaw landmark vertices
    (the canonical mesh aligned onto the rig), against 1 to 5 mm for most of the other points, so they would pull
    the fit rather than inform it.
    """
    present = set(names)
    layout = rig.markers("layout39") if rig.correspondences.get("layout39") else {}
    if layout and set(DEFAULT_LAYOUT.names) & present:
        return {n: v for n, v in layout.items() if n in present}
    n_landmarks = sum(1 for n in names if n[:1] == "L" and n[1:].isdigit())
    if {f"OF{i}" for i in range(68)} <= present:
        return {f"OF{k}": v for k, v in rig.markers("ibug68").items()}
    if n_landmarks == 68 and {f"L{i}" for i in range(68)} <= present:
        return {f"L{k}": v for k, v in rig.markers("ibug68").items()}
    if n_landmarks >= 468:
        table = list(rig.markers("mediapipe68").items())
        return {f"L{k}": v for k, v in table[0 if jaw_line else 17 :] if f"L{k}" in present}
    raise RigError(
        "no marker correspondence for this capture's names",
        fix="name the markers as the 39-marker layout does, or give RigSolver a marker -> vertex mapping",
    )


@dataclass
class _System:
    """The rig's basis at one set of present markers: ``A`` (3M x R) and its transpose; ``B`` (3R x 3M), taking
    the centred points (flattened) to the rotation columns of ``A^T G`` (``(B @ v).reshape(3, R)[j, r]`` is the
    sum over markers of ``(A_m^T [v_m]x)[r, j]``); ``normal_lam`` = A^T A + lambda I; ``At_sum``, minus the sum
    over markers of A_m^T (the translation columns of A^T G); and the neutral there (M, 3)."""

    A: np.ndarray
    At: np.ndarray
    B: np.ndarray
    normal_lam: np.ndarray
    At_sum: np.ndarray
    neutral: np.ndarray


class RigSolver:
    """Solve captures onto ``rig`` through ``marker_vertices`` (capture marker name -> rig vertex), precomputed
    once: the basis at the markers ``A`` (3M x R, float64), the normal matrix ``A^T A``, the neutral there and
    each marker's rigidity (how little the shapes move it: the weight of its pull on a frame's first alignment).
    ``regularisation`` is the Tikhonov weight lambda; None (the default) picks it per capture from the capture's
    noise (see the module docstring). ``bounded_solver`` is the inner
    solver, :func:`box_qp` (a subclass may swap it, as the benchmark does to time scipy's in its place)."""

    bounded_solver = staticmethod(box_qp)

    def __init__(
        self, rig: FaceRig, marker_vertices: Mapping[str, int], regularisation: float | None = None
    ) -> None:
        if len(marker_vertices) < 4:
            raise RigError(f"need at least 4 markers to solve onto the rig, got {len(marker_vertices)}")
        if rig.units not in _MM_PER:
            raise RigError(f"rig units {rig.units!r} are not a length unit", file=rig.source)
        if regularisation is not None and not (regularisation > 0 and math.isfinite(regularisation)):
            raise RigError(f"the regularisation must be positive, got {regularisation}")
        self.rig = rig
        self.marker_names = [str(n) for n in marker_vertices]
        self.vertices = np.array([int(v) for v in marker_vertices.values()], dtype=np.int64)
        self.regularisation = None if regularisation is None else float(regularisation)
        self.mm_per_unit = _MM_PER[rig.units]
        self.A = rig.basis(self.vertices).astype(np.float64).T.copy()  # (3M, R)
        self.neutral = rig.neutral[self.vertices].astype(np.float64)  # (M, 3)
        self.normal = self.A.T @ self.A
        motion = np.sqrt((self.A.reshape(self.n_markers, -1) ** 2).sum(axis=1))
        self.rigidity = 1.0 / (1.0 + (motion / RIGID_MOTION) ** 2)
        centred = self.neutral - self.neutral.mean(axis=0)
        self._reach = float(np.sqrt((centred**2).sum(axis=1)).max())  # the longest lever arm of a rotation
        self._stop = STOP / self.mm_per_unit
        self._lam = REGULARISATION if regularisation is None else float(regularisation)
        self._full = self._system(np.ones(self.n_markers, dtype=bool))

    @property
    def lam(self) -> float:
        """The Tikhonov weight the next frame is solved with (the last capture's choice when it is automatic)."""
        return self._lam

    def _use(self, lam: float) -> None:
        """Solve the next frames with Tikhonov weight ``lam``."""
        if lam != self._lam:
            self._lam = float(lam)
            self._full = self._system(np.ones(self.n_markers, dtype=bool))

    @property
    def n_markers(self) -> int:
        return len(self.vertices)

    def _system(self, valid: np.ndarray) -> _System:
        r = self.rig.n_shapes
        A3 = self.A.reshape(self.n_markers, 3, r)[valid]
        A = A3.reshape(-1, r)
        normal = self.normal if valid.all() else A.T @ A
        return _System(
            A=A,
            At=np.ascontiguousarray(A.T),
            B=np.einsum("mir,kij->jrmk", A3, _SKEW_BASIS).reshape(3 * r, -1).copy(),
            normal_lam=normal + self._lam * np.eye(r),
            At_sum=-A3.sum(axis=0).T,
            neutral=self.neutral[valid],
        )

    # --------------------------------------------------------------------------------------------- one frame

    def _reduced(self, sy: _System, y: np.ndarray, free_scale: bool):
        """One Gauss-Newton step's system for the weights at the aligned frame ``y`` (Mv, 3).

        Linearised about ``y``, the frame moves by ``omega x v + sigma v + t`` (``v`` = ``y`` less its centre
        ``c``): ``-G z`` with ``G = [[v]x, -v, -I]`` stacked over markers and ``z = (omega, [sigma], t)``. With
        ``d`` = neutral - ``y``, ``min |A w + G z + d|^2 + lambda |w|^2`` over ``z`` in closed form leaves
        ``min w^T H w / 2 + g^T w`` (the rigid motion projected out of A). Returns H, g, ``C = A^T G``,
        ``G^T d``, ``(G^T G)^-1`` (block diagonal, as the points are centred) and ``c``.
        """
        mv = len(y)
        r = len(sy.At)
        c = y.sum(axis=0) / mv
        v = y - c
        d3 = sy.neutral - y
        d = d3.reshape(-1)
        vf = v.reshape(-1)
        k = 7 if free_scale else 6
        C = np.empty((r, k))
        C[:, :3] = (sy.B @ vf).reshape(3, r).T
        C[:, -3:] = sy.At_sum
        S = (v.T @ v).tolist()
        M = (v.T @ d3).tolist()  # M[i][j] = sum over markers of v_i d_j
        sd = d3.sum(axis=0).tolist()
        Ginv = np.zeros((k, k))  # G^T G is block diagonal: the points are centred
        Ginv[:3, :3] = _inv_rotation_block(S)
        Ginv[-3:, -3:] = _EYE3 / mv
        # G^T d: the sum over markers of d x v, [minus v . d,] minus the sum of d
        rot = [M[2][1] - M[1][2], M[0][2] - M[2][0], M[1][0] - M[0][1]]
        if free_scale:
            C[:, 3] = -(sy.At @ vf)
            Ginv[3, 3] = 1.0 / (S[0][0] + S[1][1] + S[2][2])
            Gtd = np.array([*rot, -(M[0][0] + M[1][1] + M[2][2]), -sd[0], -sd[1], -sd[2]])
        else:
            Gtd = np.array([*rot, -sd[0], -sd[1], -sd[2]])
        CG = C @ Ginv
        H = sy.normal_lam - CG @ C.T
        g = sy.At @ d - CG @ Gtd
        return H, g, C, Gtd, Ginv, c

    def solve_frame(
        self,
        points: np.ndarray,
        scale: float,
        w0: np.ndarray | None = None,
        pose: tuple[np.ndarray, np.ndarray] | None = None,
        free_scale: bool = False,
        steps: int = GAUSS_NEWTON_STEPS,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, np.ndarray, int]:
        """Solve one frame (M, 3, capture units): returns the weights (R,), the rotation (3, 3) and translation
        (3,) with ``rig ~ s R p + t``, that scale ``s`` (``scale`` unless ``free_scale``), each marker's residual
        (M,) in rig units (NaN where missing) and the number of linear solves; NaN with fewer than 4 markers.
        ``w0`` warm-starts the weights, ``pose`` (R, t for the scaled points) the alignment (else Kabsch)."""
        r = self.rig.n_shapes
        valid = np.isfinite(points).all(axis=1)
        mv = int(valid.sum())
        if mv < 4:
            nan = np.full(r, np.nan)
            return nan, np.full((3, 3), np.nan), np.full(3, np.nan), np.nan, np.full(self.n_markers, np.nan), 0
        full = mv == self.n_markers
        sy = self._full if full else self._system(valid)
        p = points * scale if full else points[valid] * scale
        if pose is None:
            rot, shift = kabsch(p, sy.neutral, self.rigidity[valid])
        else:
            rot, shift = pose
        s_rel = 1.0
        w = w0  # a warm start: weights in [0, 1] (the last frame's, as solve() passes them)
        solves = 0
        for _ in range(steps):
            y = p @ (s_rel * rot).T + shift
            H, g, C, Gtd, Ginv, c = self._reduced(sy, y, free_scale)
            w, k = self.bounded_solver(H, -g, w)
            solves += k
            # the pose step that goes with w: z = -(G^T G)^-1 G^T (A w + d) = (omega, [sigma], t); the aligned
            # frame becomes y' = (1 + sigma) R(omega) (y - c) + c + t
            z = -Ginv @ (Gtd + C.T @ w)
            zl = z.tolist()
            sigma = zl[3] if free_scale else 0.0
            dr = _rodrigues(zl[:3])
            rot = dr @ rot
            shift = (1.0 + sigma) * (dr @ (shift - c)) + c + z[-3:]
            s_rel *= 1.0 + sigma
            # stop once the step moves no marker by more than STOP (what is left is a fraction of it)
            turn = max(abs(zl[0]), abs(zl[1]), abs(zl[2])) + abs(sigma)
            if turn * self._reach + max(abs(zl[-1]), abs(zl[-2]), abs(zl[-3])) < self._stop:
                break
        gap = (p @ (s_rel * rot).T + shift - sy.neutral).reshape(-1) - sy.A @ w
        gap = np.sqrt((gap.reshape(mv, 3) ** 2).sum(axis=1))
        if full:
            return w, rot, shift, scale * s_rel, gap, solves
        res = np.full(self.n_markers, np.nan)
        res[valid] = gap
        return w, rot, shift, scale * s_rel, res, solves

    # ------------------------------------------------------------------------------------------- a capture

    def _columns(self, capture: Capture) -> np.ndarray:
        try:
            return np.array([capture.index(n) for n in self.marker_names], dtype=np.int64)
        except KeyError as exc:
            raise RigError(f"the capture lacks solver marker {exc.args[0]}", file=capture.source) from None

    def initial_poses(self, frames: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray]:
        """Every frame's first alignment at once: Kabsch of the scaled frame (N, M, 3) onto the neutral markers,
        each marker weighted by its rigidity (0 where missing), as rotations (N, 3, 3) and translations (N, 3)."""
        valid = np.isfinite(frames).all(axis=2)
        p = np.where(valid[..., None], frames, 0.0) * scale
        w = valid * self.rigidity
        return kabsch(p, np.broadcast_to(self.neutral, p.shape), w)

    def estimate_scale(self, capture: Capture) -> float:
        """The capture's one scale (rig units per capture unit): a similarity from the per-marker median frame
        onto the neutral markers, refined as the median scale of up to :data:`SCALE_FRAMES` frames solved with
        the scale free."""
        frames = capture.frames[:, self._columns(capture)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a marker missing in every frame: NaN, dropped
            median = np.nanmedian(frames, axis=0)
        ok = np.isfinite(median).all(axis=1)
        if ok.sum() < 4:
            raise RigError("fewer than 4 markers are ever present: cannot place the capture on the rig")
        src, dst = median[ok], self.neutral[ok]
        xs = src - src.mean(axis=0)
        xd = dst - dst.mean(axis=0)
        sv = np.linalg.svd(xd.T @ xs, compute_uv=False)
        if not np.sum(xs * xs) > 0:
            raise RigError("the capture's markers all coincide: cannot place it on the rig")
        s0 = float(sv.sum() / np.sum(xs * xs))  # the Umeyama scale (a reflection would only lower it)
        scales, _ = self._pilot(frames, s0, free_scale=True)
        scales = scales[np.isfinite(scales) & (scales > 0)]
        return float(np.median(scales)) if scales.size else s0

    def _pilot(self, frames: np.ndarray, scale: float, free_scale: bool) -> tuple[np.ndarray, np.ndarray]:
        """Solve up to :data:`SCALE_FRAMES` frames spread evenly over ``frames`` (N, M, 3) on their own: each
        one's scale and the residuals (rig units, NaN where missing), for the scale and the noise estimates."""
        n = len(frames)
        picks = np.unique(np.linspace(0, n - 1, min(SCALE_FRAMES, n)).astype(int))
        rots, shifts = self.initial_poses(frames[picks], scale)
        out = [
            self.solve_frame(frames[i], scale, pose=(rots[j], shifts[j]), free_scale=free_scale)
            for j, i in enumerate(picks)
        ]
        return np.array([o[3] for o in out], dtype=np.float64), np.array([o[4] for o in out])

    def noise_lambda(self, frames: np.ndarray, scale: float) -> float:
        """The Tikhonov weight for these frames (N, M, 3, capture units) at ``scale``: the mean squared residual
        per coordinate of a pilot solve at the ceiling, clipped to [REGULARISATION_FLOOR, REGULARISATION]."""
        self._use(REGULARISATION)
        _, res = self._pilot(frames, scale, free_scale=False)
        res = res[np.isfinite(res)]
        if not res.size:
            return REGULARISATION
        variance = float(np.mean(res * res)) / 3.0
        return min(max(variance, REGULARISATION_FLOOR), REGULARISATION)

    def solve(self, capture: Capture, units_scale: float | None = None) -> SolveResult:
        """Solve every frame of ``capture`` (see the module docstring). ``units_scale`` fixes the scale (rig
        units per capture unit, e.g. 0.1 for a capture in mm of a face the rig's size); None estimates it."""
        cols = self._columns(capture)
        frames = capture.frames[:, cols]
        if self.regularisation is None:
            self._use(REGULARISATION)
        scale = float(units_scale) if units_scale is not None else self.estimate_scale(capture)
        if not (np.isfinite(scale) and scale > 0):
            raise RigError(f"the capture-to-rig scale must be positive, got {scale}")
        self._use(self.noise_lambda(frames, scale) if self.regularisation is None else self.regularisation)
        nf, r, m = capture.n_frames, self.rig.n_shapes, self.n_markers
        weights = np.full((nf, r), np.nan)
        rotations = np.full((nf, 3, 3), np.nan)
        translations = np.full((nf, 3), np.nan)
        residual = np.full((nf, m), np.nan)
        solves = np.zeros(nf, dtype=np.int64)
        kab_r, kab_t = self.initial_poses(frames, scale)
        last = None
        for i in range(nf):
            pose = (kab_r[i], kab_t[i])
            if last is not None:
                # carry the last frame's correction of its Kabsch pose over to this frame's Kabsch pose
                j = last
                back = rotations[j] @ kab_r[j].T
                pose = (back @ kab_r[i], back @ (kab_t[i] - kab_t[j]) + translations[j])
            w, rot, shift, _, res, k = self.solve_frame(
                frames[i], scale, None if last is None else weights[last], pose
            )
            weights[i], rotations[i], translations[i], residual[i], solves[i] = w, rot, shift, res, k
            if np.isfinite(w).all():
                last = i
        return SolveResult(
            weights=weights,
            names=list(self.rig.names),
            markers=list(self.marker_names),
            residual_mm=residual * self.mm_per_unit,
            scale=scale,
            rotations=rotations,
            translations=translations,
            rate=capture.rate,
            start_time=capture.start_time,
            units=capture.units,
            source=capture.source,
            solves=solves,
            meta={
                "regularisation": self._lam,
                "regularisation_chosen": self.regularisation is None,
                "units_scale_given": units_scale is not None,
            },
        )

    # ---------------------------------------------------------------------------------------- observability

    def observability(self) -> np.ndarray:
        """Per shape, how far (rig units, at weight 1) its motion at the markers lies from every combination of
        the other shapes' motion and a rigid motion of the markers: 0 for a shape the markers cannot tell from
        the others. A weight error e changes the best fit by at least ``e`` times this."""
        v = self.neutral - self.neutral.mean(axis=0)
        G = np.hstack([np.concatenate([_skew(x) for x in v]), -np.tile(np.eye(3), (self.n_markers, 1))])
        A = self.A - G @ np.linalg.lstsq(G, self.A, rcond=None)[0]  # a rigid motion of the markers projected out
        # the distance of column j from the span of the others is 1 / sqrt((A^T A)^-1_jj); a tiny ridge keeps
        # the inverse finite where a column is 0 or repeats another
        gram = A.T @ A
        eps = 1e-12 * max(float(np.trace(gram)), 1e-300)
        inv_diag = np.diag(np.linalg.inv(gram + eps * np.eye(len(gram))))
        return np.sqrt(np.maximum(1.0 / inv_diag - eps, 0.0))


def solve_capture(
    capture: Capture, rig: FaceRig | None = None, units_scale: float | None = None, jaw_line: bool = False
) -> SolveResult:
    """Solve a capture onto ``rig`` (the shipped one by default) through the correspondence its marker names
    imply (:func:`capture_correspondence`; ``jaw_line`` keeps MediaPipe's jaw-line points)."""
    rig = load_rig() if rig is None else rig
    return RigSolver(rig, capture_correspondence(rig, capture.names, jaw_line)).solve(capture, units_scale)
