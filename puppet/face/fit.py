"""From a capture to a face model, and what each component does in words a person can read.

``build_model`` runs the cleaning pipeline, fits the PCA and records where the model came from; ``describe``
ranks the markers each component moves and, where the marker names follow the default layout, says what the
motion is (jaw open, lateral jaw, lips, brows, ...), as the paper reads its own components.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from puppet.capture.capture import Capture
from puppet.capture.clean import CleanResult, clean
from puppet.capture.layout import DEFAULT_LAYOUT, FaceLayout, layout_to_json
from puppet.errors import name_list
from puppet.face.model import FORMAT_VERSION, FaceModel, ModelError, file_hash

AXES = "xyz"


def layout_for(names: list[str]) -> FaceLayout | None:
    """The layout a capture's marker names follow (in any order), else None: the default layout when they are
    exactly its markers, or a tracker's landmark layout (MediaPipe FaceMesh ``L0`` .. ``L467``, iBUG 68 as
    ``OF0`` .. ``OF67`` or ``L0`` .. ``L67``; a few landmarks may be missing, see
    :func:`puppet.capture.landmarks.landmark_layout_for`)."""
    if set(names) == set(DEFAULT_LAYOUT.names):
        return DEFAULT_LAYOUT
    from puppet.capture.landmarks import landmark_layout_for

    return landmark_layout_for(names)


def links_by_name(layout: FaceLayout) -> list[tuple[str, str]]:
    """The layout's wireframe links as pairs of marker names, valid whatever order a capture lists them in."""
    return [(layout.names[a], layout.names[b]) for a, b in layout.links]


def orient_components(model: FaceModel, layout: FaceLayout | None) -> np.ndarray:
    """Choose each component's sign so that positive coefficients read naturally; returns the signs applied.

    With a known layout, a component whose jaw motion is mostly vertical is signed so that +c opens the jaw
    (the jaw moves down, -y), mostly lateral so that +c moves it toward +x, mostly forward so that +c protrudes
    (+z). Components that do not move the jaw keep the solver's deterministic sign, except on a landmark
    layout, where one that parts the lips (the lower lip's mean against the upper's, vertically) is signed so
    that +c opens the mouth. Directions are the layout's (y up, z forward): a landmark layout's capture (image
    axes, y down) is turned into that frame first (:func:`~puppet.capture.landmarks.face_rotation`), and its
    depth counts ``depth_weight`` (half) in choosing the jaw's axis.
    """
    from puppet.capture.landmarks import LandmarkLayout, face_rotation, skull_relative

    signs = np.ones(model.k)
    if layout is None:
        return signs
    names = model.names
    where = {n: i for i, n in enumerate(names)}

    def members(region: str) -> list[int]:
        return [where[n] for n in layout.regions.get(region, ()) if n in where]

    jaw = members("jaw")
    if not jaw:
        return signs
    upper, lower = members("upper_lip"), members("lower_lip")
    lips = isinstance(layout, LandmarkLayout) and bool(upper) and bool(lower)
    rot = face_rotation(layout, names, model.mean)
    depth = np.array([1.0, 1.0, float(getattr(layout, "depth_weight", 1.0))])  # a tracker's depth counts less
    for i in range(model.k):
        disp = skull_relative(layout, names, model.components[i].reshape(-1, 3) @ rot.T) * depth
        d = disp[jaw].mean(axis=0)
        mag = np.linalg.norm(disp, axis=1)
        if np.linalg.norm(d) < 0.25 * mag.max():
            gap = disp[lower, 1].mean() - disp[upper, 1].mean() if lips else 0.0
            if gap >= 0.25 * mag.max():  # the lower lip rises against the upper: +c should open
                signs[i] = -1.0
            continue
        axis = int(np.argmax(np.abs(d)))
        want = -1.0 if axis == 1 else 1.0
        if np.sign(d[axis]) != want:
            signs[i] = -1.0
    model.components *= signs[:, None]
    model._bases.clear()
    model._proj = None
    return signs


def build_model(
    capture: Capture,
    k: int | None = None,
    variance: float = 0.99,
    do_clean: bool = True,
    stabilise_head: bool = True,
    rigid: list[str] | None = None,
    drop_unseen: bool = True,
) -> tuple[FaceModel, CleanResult]:
    """Clean a capture, fit its PCA face and fill in the metadata a saved model carries.

    Markers the capture never sees (virtual or phantom labels, common in Vicon and Motion Analysis files) are
    dropped first, and named in ``metadata["dropped"]``; with ``drop_unseen`` False they are an error. A capture in
    which nothing moves is an error, as is a ``rigid`` name the capture does not have."""
    if rigid:
        unknown = [r for r in rigid if r not in capture.names]
        if unknown:
            raise ValueError(
                f"--rigid names markers the capture does not have: {name_list(unknown)}; "
                f"it has {name_list(capture.names, 12)}"
            )
    unseen = [capture.names[m] for m in np.flatnonzero(capture.missing.all(axis=0))]
    if unseen and len(unseen) == capture.n_markers:
        raise ValueError("no marker is seen in any frame: nothing to fit")
    if unseen and not drop_unseen:
        raise ValueError(
            f"{len(unseen)} marker(s) never seen in the capture: {name_list(unseen)} "
            "(leave out --keep-unseen to drop them)"
        )
    if unseen:
        keep = [i for i in range(capture.n_markers) if capture.names[i] not in set(unseen)]
        capture = capture.copy(frames=capture.frames[:, keep], names=[capture.names[i] for i in keep])
    result = clean(capture, fill=do_clean, stabilise_head=stabilise_head, rigid=rigid)
    cap = result.capture
    if cap.missing.any():
        bad = [cap.names[m] for m in np.flatnonzero(cap.missing.any(axis=0))]
        if not do_clean:
            raise ValueError(
                f"{len(bad)} marker(s) have gaps (frames where they are not seen) and --no-fill leaves them: "
                f"{name_list(bad)}; leave out --no-fill to fill them"
            )
        raise ValueError(f"{len(bad)} marker(s) have gaps cleaning could not fill: {name_list(bad)}")
    flat = cap.flat()
    # every value is finite here; the spread summed block by block, with no frame-sized temporaries
    spread = 0.0
    if len(flat) > 1:
        mu, sq = flat.mean(axis=0), np.zeros(flat.shape[1])
        for s in range(0, len(flat), 8192):
            d = flat[s : s + 8192] - mu
            sq += np.einsum("ij,ij->j", d, d)
        spread = float(np.sqrt(sq.max() / len(flat)))
    if not spread > 1e-9 * max(float(flat.max()), -float(flat.min()), 1.0):
        raise ValueError(
            f"nothing moves: every marker holds still over the {cap.n_frames} frames; PCA needs motion"
        )
    layout = layout_for(cap.names)
    meta: dict = {
        "format_version": FORMAT_VERSION,
        "names": cap.names,
        "rate": cap.rate,
        "units": cap.units,
        "source": Path(capture.source).name if capture.source else None,
        "source_sha256": file_hash(capture.source) if capture.source and Path(capture.source).is_file() else None,
        "n_source_frames": cap.n_frames,
        "fill": result.fill.summary(),
        "stabilised_on": result.stabilised_on,
        "dropped": unseen,
        "links": links_by_name(layout) if layout else [],
        "layout": layout_to_json(layout) if layout else None,
    }
    model = FaceModel.fit(cap.flat(), k=k, variance=variance, metadata=meta)
    orient_components(model, layout)
    return model, result


@dataclass(frozen=True)
class ComponentReading:
    """What one component does: its share of variance, the markers it moves most and a reading in words."""

    index: int
    variance_ratio: float
    stddev_mm: float
    top_markers: list[tuple[str, float, str]]  # name, displacement per sigma, dominant direction
    reading: str


def _direction(v: np.ndarray) -> str:
    axis = int(np.argmax(np.abs(v)))
    words = {0: ("+x", "-x"), 1: ("up", "down"), 2: ("forward", "back")}
    return words[axis][0 if v[axis] >= 0 else 1]


def _reading(names: list[str], disp: np.ndarray, layout: FaceLayout) -> str:
    """A plain-words reading of one component's (M, 3) displacement per +1 sigma, from the layout's regions.

    ``disp`` is in the layout's frame (y up, z forward; :func:`describe` turns a landmark capture into it). A
    region reads when it carries enough of the motion's energy: the thresholds are set on the default layout
    (e.g. the brows 30%), and for another layout, or markers missing, they scale with the region's share of the
    markers against its share there, so that 20 brow landmarks among MediaPipe's 468 need as much motion per
    landmark as 6 brow markers among 39 do."""
    energy = np.sum(disp**2, axis=1)
    total = energy.sum()
    if total <= 0:
        return "no motion"
    where = {n: i for i, n in enumerate(names)}

    def members(region: str) -> list[int]:
        return [where[n] for n in layout.regions.get(region, ()) if n in where]

    def share(region: str) -> float:
        idx = members(region)
        return float(energy[idx].sum() / total) if idx else 0.0

    def mean_disp(region: str) -> np.ndarray:
        idx = members(region)
        return disp[idx].mean(axis=0) if idx else np.zeros(3)

    def needs(threshold: float, *regions: str) -> float:
        """The share ``regions`` must carry: ``threshold`` on the default layout, scaled by marker counts."""
        if layout is DEFAULT_LAYOUT and len(names) == DEFAULT_LAYOUT.n_markers:
            return threshold
        here = sum(len(members(r)) for r in regions) / max(len(names), 1)
        there = sum(len(DEFAULT_LAYOUT.regions.get(r, ())) for r in regions) / DEFAULT_LAYOUT.n_markers
        return threshold * here / there if there > 0 and here > 0 else threshold

    lips = share("upper_lip") + share("lower_lip") + share("mouth_corners")
    depth = float(getattr(layout, "depth_weight", 1.0))  # a tracker's depth is its guess: it counts less
    seen = disp * np.array([1.0, 1.0, depth])
    biggest = np.abs(seen).max()
    groups: list[tuple[float, list[str]]] = []  # (strength: share over the share needed, phrases)
    mouth: list[str] = []
    jd = mean_disp("jaw") * np.array([1.0, 1.0, depth])
    lip_motion = max(np.linalg.norm(mean_disp("lower_lip")), np.linalg.norm(mean_disp("upper_lip")))
    strength = share("jaw") / needs(0.2, "jaw")
    if strength > 1 and np.linalg.norm(jd) >= 0.6 * lip_motion:
        axis = int(np.argmax(np.abs(jd)))
        if axis == 1:
            mouth.append("opens the jaw" if jd[1] < 0 else "closes the jaw")
        elif axis == 0:
            mouth.append("moves the jaw sideways (lateral jaw)")
        else:
            mouth.append("pushes the jaw forward" if jd[2] > 0 else "pulls the jaw back")
    lip_strength = lips / needs(0.25, "upper_lip", "lower_lip", "mouth_corners")
    if lip_strength > 1:
        ld = (mean_disp("upper_lip") + mean_disp("lower_lip")) / 2 * depth
        gap = mean_disp("lower_lip")[1] - mean_disp("upper_lip")[1]  # < 0: the lips part
        corners = members("mouth_corners")
        spread = 0.0
        if len(corners) >= 2:
            xs = np.array([layout.neutral[layout.index(names[i])][0] for i in corners])
            spread = float(np.sum(np.sign(xs) * disp[corners, 0]) / len(corners))
        if not mouth and abs(gap) > 0.3 * biggest:
            mouth.append("opens the mouth" if gap < 0 else "closes the mouth")
        if ld[2] > 0.3 * biggest:
            mouth.append("protrudes the lips")
        elif ld[2] < -0.3 * biggest:
            mouth.append("pulls the lips back")
        if abs(spread) > 0.3 * biggest:
            mouth.append("spreads the lips" if spread > 0 else "narrows the lips")
    if mouth:
        groups.append((max(strength, lip_strength), mouth))
    strength = share("brows") / needs(0.3, "brows")
    if strength > 1:
        groups.append((strength, ["raises the brows" if mean_disp("brows")[1] > 0 else "lowers the brows"]))
    strength = share("eyes") / needs(0.3, "eyes")
    if strength > 1:
        groups.append((strength, ["closes the eyes (blink)" if mean_disp("eyes")[1] < 0 else "opens the eyes"]))
    strength = share("cheeks") / needs(0.3, "cheeks")
    if strength > 1:
        groups.append((strength, ["moves the cheeks"]))
    groups.sort(key=lambda g: -g[0])  # the strongest motion is said first
    parts = [p for _, phrases in groups for p in phrases]
    return ", ".join(parts) if parts else "a mixed motion"


def describe(model: FaceModel, n: int | None = None, top: int = 5) -> list[ComponentReading]:
    """Readings of the leading ``n`` components (all by default): top markers and, with a layout, words.

    Directions (up, forward, +x toward the subject's left) are the layout's frame: a landmark layout's capture,
    in its tracker's axes, is turned into it by fitting the mean face onto the layout's neutral
    (:func:`~puppet.capture.landmarks.face_rotation`); without a layout they are the capture's own axes."""
    from puppet.capture.landmarks import face_rotation, skull_relative

    names = model.names
    layout = layout_for(names)
    rot = face_rotation(layout, names, model.mean)
    n = model.k if n is None else min(n, model.k)
    out = []
    for i in range(n):
        disp = (model.components[i] * model.stddev[i]).reshape(-1, 3) @ rot.T
        mag = np.linalg.norm(disp, axis=1)
        order = np.argsort(mag)[::-1][:top]
        tops = [(names[j], float(mag[j]), _direction(disp[j])) for j in order]
        if layout:
            reading = _reading(names, skull_relative(layout, names, disp), layout)
        else:
            reading = "moves " + ", ".join(t[0] for t in tops[:3])
        out.append(
            ComponentReading(
                i + 1, float(model.explained_variance_ratio[i]), float(model.stddev[i]), tops, reading
            )
        )
    return out


def scores(model: FaceModel, capture: Capture) -> np.ndarray:
    """Each frame's coefficients in sigma, (N, k), from a cleaned capture with the model's markers."""
    order = [capture.index(n) for n in model.names]
    same = order == list(range(capture.n_markers))  # the capture the model came from: no reordered copy
    flat = capture.flat() if same else capture.frames[:, order].reshape(capture.n_frames, -1)
    return model.project(flat)


# ---------------------------------------------------------------------------------------------------- rigs
def fit_rig_space(
    weights: np.ndarray,
    deltas: np.ndarray,
    neutral: np.ndarray,
    k: int | None = None,
    variance: float = 0.99,
    metadata: dict | None = None,
    gram: np.ndarray | None = None,
) -> FaceModel:
    """The paper's PCA of a rig performance's geometry, fitted exactly without forming the geometry.

    Every frame's face is ``neutral + w @ B`` (``w`` the frame's R rig weights, ``B`` the (R, D) expression
    displacements), so the centred geometry is ``W_c B`` and its principal directions lie in the row space of
    ``B``: with the metric ``G = B B^T = L L^T`` and the weights' covariance ``C``, the eigenvectors ``v`` of
    ``L^T C L`` give rig directions ``a = L^-T v`` whose geometry ``a B`` is orthonormal and whose eigenvalues are
    the geometry's variances. This is the dense fit (D = 3V values a frame) at the cost of an R x R problem, and
    the components come out as rig weights too: ``rig_components[i] = stddev[i] * a_i``.
    """
    W = np.asarray(weights, dtype=np.float64)
    if W.ndim != 2 or W.shape[0] < 2:
        raise ModelError(f"need at least 2 frames of rig weights to fit a model, got shape {W.shape}")
    ok = np.isfinite(W).all(axis=1)
    if ok.sum() < 2:
        raise ModelError("fewer than 2 frames have every rig weight; nothing to fit")
    W = W[ok]
    n, r = W.shape
    if np.ptp(W, axis=0).max() < 1e-9:
        raise ModelError("nothing moves: every frame of the performance has the same rig weights")
    B = np.asarray(deltas, dtype=np.float64).reshape(r, -1)
    G = B @ B.T if gram is None else np.array(gram, dtype=np.float64)  # ``gram``: the rig's own, worked out once
    G += np.eye(r) * (1e-12 * max(float(np.trace(G)), 1e-300))  # shapes that never move anything stay solvable
    L = np.linalg.cholesky(G)
    w_mean = W.mean(axis=0)
    Wc = W - w_mean
    C = (Wc.T @ Wc) / (n - 1)
    M = L.T @ C @ L
    var, V = np.linalg.eigh(M)
    order = np.argsort(var)[::-1]
    var, V = np.maximum(var[order], 0.0), V[:, order]
    total = float(np.trace(C @ G))
    if total <= 0:
        raise ModelError("nothing moves: every frame of the performance has the same rig weights")
    if k is None:
        cum = np.cumsum(var) / total
        k = int(np.searchsorted(cum, min(variance, cum[-1]) - 1e-12) + 1)
    k = int(min(max(k, 1), r, n - 1))
    A = np.linalg.solve(L.T, V[:, :k]).T  # (k, R): rig directions of unit geometry
    comps = A @ B
    # sign: +c raises the rig shape that moves the face most in each component (PC1 opens the jaw)
    sizes = np.linalg.norm(B.reshape(r, -1, 3), axis=2).max(axis=1)
    signs = np.sign(A[np.arange(k), np.argmax(np.abs(A) * sizes, axis=1)])
    signs[signs == 0] = 1.0
    A *= signs[:, None]
    comps *= signs[:, None]
    std = np.sqrt(var[:k])
    mean = np.asarray(neutral, dtype=np.float64).reshape(-1) + w_mean @ B
    meta = dict(metadata or {})
    meta.setdefault("solver", "rig-space")
    meta.setdefault("n_frames", n)
    return FaceModel(mean, comps, std, var[:k] / total, meta, rig_mean=w_mean, rig_components=A * std[:, None])


def rig_scores(
    model: FaceModel, weights: np.ndarray, deltas: np.ndarray, gram: np.ndarray | None = None
) -> np.ndarray:
    """Each frame's coefficients in sigma for rig weights (N, R): the projection of its geometry onto the
    components, worked out in rig space (``(w - rig_mean) B B^T a_i / s_i``)."""
    W = np.asarray(weights, dtype=np.float64)
    if gram is None:
        B = np.asarray(deltas, dtype=np.float64).reshape(W.shape[1], -1)
        gram = B @ B.T
    A = model.rig_components / model.stddev[:, None]
    return ((W - model.rig_mean) @ gram @ A.T) / model.stddev


SHAPE_WORDS: dict[str, str] = {
    "jawOpen": "opens the jaw",
    "jawForward": "pushes the jaw forward",
    "jawLeft": "moves the jaw sideways",
    "jawRight": "moves the jaw sideways",
    "mouthClose": "closes the lips over an open jaw",
    "mouthFunnel": "funnels the lips",
    "mouthPucker": "puckers the lips",
    "mouthLeft": "pulls the mouth sideways",
    "mouthRight": "pulls the mouth sideways",
    "mouthSmile": "smiles",
    "mouthFrown": "frowns",
    "mouthDimple": "dimples the mouth corners",
    "mouthStretch": "stretches the mouth",
    "mouthRollLower": "rolls the lower lip in",
    "mouthRollUpper": "rolls the upper lip in",
    "mouthShrugLower": "raises the lower lip",
    "mouthShrugUpper": "raises the upper lip",
    "mouthPress": "presses the lips",
    "mouthLowerDown": "lowers the lower lip",
    "mouthUpperUp": "raises the upper lip",
    "browDown": "lowers the brows",
    "browInnerUp": "raises the inner brows",
    "browOuterUp": "raises the outer brows",
    "cheekPuff": "puffs the cheeks",
    "cheekSquint": "squints the cheeks",
    "cheekRaiser": "raises the cheeks",
    "noseSneer": "sneers",
    "eyeBlink": "closes the eyes",
    "eyeSquint": "squints",
    "eyeWide": "widens the eyes",
    "eyeLookDown": "looks down",
    "eyeLookUp": "looks up",
    "eyeLookIn": "looks sideways",
    "eyeLookOut": "looks sideways",
    "PupilDilate": "dilates the pupils",
}
"""What each rig shape does, in words (shape names without their ``_L``/``_R`` side)."""

DIRECTIONAL = {"jawLeft", "jawRight", "mouthLeft", "mouthRight", "eyeLookIn", "eyeLookOut"}
"""Shapes that come in opposite pairs: one lowered reads as the other raised."""


@dataclass(frozen=True)
class RigReading:
    """What one component of a rig model does: its share of variance, the rig weights it moves most per sigma
    (largest first) and a reading in words."""

    index: int
    variance_ratio: float
    top_shapes: list[tuple[str, float]]
    reading: str


def _base(shape: str) -> str:
    return shape[:-2] if shape.endswith(("_L", "_R")) else shape


def describe_rig(model: FaceModel, n: int | None = None, top: int = 5) -> list[RigReading]:
    """Read each of the first ``n`` components of a rig model in rig terms ("jawOpen 0.62, mouthLowerDown_L
    0.21, ...": weight change per sigma, the shapes that move the face most first) and in words."""
    if not model.has_rig:
        raise ModelError("this model has no rig weights to read")
    names = model.rig_names or [f"shape{i + 1}" for i in range(model.rig_mean.size)]
    sizes = np.asarray((model.metadata.get("rig") or {}).get("shape_sizes") or np.ones(len(names)), dtype=float)
    out = []
    for i in range(model.k if n is None else min(n, model.k)):
        row = model.rig_components[i]
        effect = np.abs(row) * sizes  # how far each shape's share moves the face
        order = np.argsort(-effect)
        tops = [(names[j], float(row[j])) for j in order[:top]]
        words: list[str] = []
        biggest = effect[order[0]] or 1.0
        strong = [j for j in order[:4] if effect[j] >= 0.35 * biggest]
        for j in strong:
            base = _base(names[j])
            phrase = SHAPE_WORDS.get(base, base)
            sides = {np.sign(row[m]) for m in strong if _base(names[m]) == base}
            if base in DIRECTIONAL:
                pass  # jawLeft down is jawRight up: the same motion either way
            elif len(sides) > 1:
                phrase += " on one side"
            elif row[j] < 0:
                phrase = f"undoes '{phrase}'"
            if phrase not in words:
                words.append(phrase)
        out.append(RigReading(i + 1, float(model.explained_variance_ratio[i]), tops, ", ".join(words)))
    return out


def _rig_markers(rig) -> dict[str, int]:
    try:
        return {str(n): int(v) for n, v in rig.markers("layout39").items()}
    except Exception:  # noqa: BLE001 - a rig without the layout's correspondence simply shows no markers
        return {}


def build_rig_model(capture, rig, k: int | None = None, variance: float = 0.99) -> tuple[FaceModel, np.ndarray]:
    """Fit the PCA face of a rig-weight capture (:class:`~puppet.capture.weights.WeightCapture`, e.g. a Live
    Link Face take) on ``rig``'s head geometry; returns the model and each frame's coefficients in sigma.

    The model is a mesh face over every vertex of the rig (it renders as the head), holds its components as rig
    weights, and its metadata names the rig, its shapes and parts, and the capture it came from.
    """
    from puppet.capture.arkit import rig_weights

    W, unmapped = rig_weights(capture, list(rig.names))
    filled = np.where(np.isfinite(W), W, np.nanmean(np.where(np.isfinite(W), W, np.nan), axis=0))
    filled = np.nan_to_num(filled)
    src = capture.source
    meta: dict = {
        "format_version": FORMAT_VERSION,
        "kind": "mesh",
        "mesh": {"n_vertices": int(len(rig.neutral))},
        "rig": {
            "name": getattr(rig, "name", "ict_head"),
            "shapes": list(rig.names),
            "parts": {p: list(map(int, v)) for p, v in dict(rig.parts).items()},
            "units": getattr(rig, "units", "cm"),
            "unmapped": list(unmapped),
            # how far each shape moves the face at full weight (its largest vertex displacement): readings rank
            # a component's shapes by what they do to the face, not by their weights alone
            "shape_sizes": [float(v) for v in rig.shape_sizes],
            # the paper's 39 markers sampled on the head (its vertices), and their Figure 3 wireframe
            "markers": _rig_markers(rig),
        },
        "links": links_by_name(DEFAULT_LAYOUT),
        "rate": capture.rate,
        "units": getattr(rig, "units", "cm"),
        "source": Path(src).name if src else None,
        "source_sha256": file_hash(src) if src and Path(src).is_file() else None,
        "n_source_frames": capture.n_frames,
    }
    model = fit_rig_space(filled, rig.deltas, rig.neutral, k=k, variance=variance, metadata=meta, gram=rig.gram)
    return model, rig_scores(model, filled, rig.deltas, rig.gram)
