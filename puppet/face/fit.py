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
from puppet.face.model import FORMAT_VERSION, FaceModel, file_hash

AXES = "xyz"


def layout_for(names: list[str]) -> FaceLayout | None:
    """The default layout when a capture's markers are exactly its markers (in any order), else None."""
    return DEFAULT_LAYOUT if set(names) == set(DEFAULT_LAYOUT.names) else None


def links_by_name(layout: FaceLayout) -> list[tuple[str, str]]:
    """The layout's wireframe links as pairs of marker names, valid whatever order a capture lists them in."""
    return [(layout.names[a], layout.names[b]) for a, b in layout.links]


def orient_components(model: FaceModel, layout: FaceLayout | None) -> np.ndarray:
    """Choose each component's sign so that positive coefficients read naturally; returns the signs applied.

    With a known layout, a component whose jaw motion is mostly vertical is signed so that +c opens the jaw
    (the jaw moves down, -y), mostly lateral so that +c moves it toward +x, mostly forward so that +c protrudes
    (+z). Components that do not move the jaw keep the solver's deterministic sign.
    """
    signs = np.ones(model.k)
    if layout is None:
        return signs
    names = model.names
    jaw = [names.index(n) for n in layout.regions.get("jaw", ()) if n in names]
    if not jaw:
        return signs
    disp = model.components.reshape(model.k, -1, 3)
    for i in range(model.k):
        d = disp[i, jaw].mean(axis=0)
        mag = np.linalg.norm(disp[i], axis=1)
        if np.linalg.norm(d) < 0.25 * mag.max():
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
) -> tuple[FaceModel, CleanResult]:
    """Clean a capture, fit its PCA face and fill in the metadata a saved model carries."""
    result = clean(capture, fill=do_clean, stabilise_head=stabilise_head, rigid=rigid)
    cap = result.capture
    if cap.missing.any():
        bad = [cap.names[m] for m in np.flatnonzero(cap.missing.any(axis=0))]
        raise ValueError(f"markers still missing after cleaning (never seen in the capture?): {', '.join(bad)}")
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
    """A plain-words reading of one component's (M, 3) displacement per +1 sigma, from the layout's regions."""
    energy = np.sum(disp**2, axis=1)
    total = energy.sum()
    if total <= 0:
        return "no motion"

    def share(region: str) -> float:
        idx = [names.index(n) for n in layout.regions.get(region, ()) if n in names]
        return float(energy[idx].sum() / total) if idx else 0.0

    def mean_disp(region: str) -> np.ndarray:
        idx = [names.index(n) for n in layout.regions.get(region, ()) if n in names]
        return disp[idx].mean(axis=0) if idx else np.zeros(3)

    lips = share("upper_lip") + share("lower_lip") + share("mouth_corners")
    parts: list[str] = []
    jd = mean_disp("jaw")
    lip_motion = max(np.linalg.norm(mean_disp("lower_lip")), np.linalg.norm(mean_disp("upper_lip")))
    if share("jaw") > 0.2 and np.linalg.norm(jd) >= 0.6 * lip_motion:
        axis = int(np.argmax(np.abs(jd)))
        if axis == 1:
            parts.append("opens the jaw" if jd[1] < 0 else "closes the jaw")
        elif axis == 0:
            parts.append("moves the jaw sideways (lateral jaw)")
        else:
            parts.append("pushes the jaw forward" if jd[2] > 0 else "pulls the jaw back")
    if lips > 0.25:
        ld = (mean_disp("upper_lip") + mean_disp("lower_lip")) / 2
        corners = [names.index(n) for n in layout.regions.get("mouth_corners", ()) if n in names]
        spread = 0.0
        if len(corners) >= 2:
            xs = np.array([layout.neutral[layout.index(names[i])][0] for i in corners])
            spread = float(np.sum(np.sign(xs) * disp[corners, 0]) / len(corners))
        if ld[2] > 0.3 * np.abs(disp).max():
            parts.append("protrudes the lips")
        elif ld[2] < -0.3 * np.abs(disp).max():
            parts.append("pulls the lips back")
        if abs(spread) > 0.3 * np.abs(disp).max():
            parts.append("spreads the lips" if spread > 0 else "narrows the lips")
    if share("brows") > 0.3:
        parts.append("raises the brows" if mean_disp("brows")[1] > 0 else "lowers the brows")
    if share("eyes") > 0.3:
        parts.append("closes the eyes (blink)" if mean_disp("eyes")[1] < 0 else "opens the eyes")
    if share("cheeks") > 0.3:
        parts.append("moves the cheeks")
    return ", ".join(parts) if parts else "a mixed motion"


def describe(model: FaceModel, n: int | None = None, top: int = 5) -> list[ComponentReading]:
    """Readings of the leading ``n`` components (all by default): top markers and, with a layout, words."""
    names = model.names
    layout = layout_for(names)
    n = model.k if n is None else min(n, model.k)
    out = []
    for i in range(n):
        disp = (model.components[i] * model.stddev[i]).reshape(-1, 3)
        mag = np.linalg.norm(disp, axis=1)
        order = np.argsort(mag)[::-1][:top]
        tops = [(names[j], float(mag[j]), _direction(disp[j])) for j in order]
        reading = _reading(names, disp, layout) if layout else "moves " + ", ".join(t[0] for t in tops[:3])
        out.append(
            ComponentReading(
                i + 1, float(model.explained_variance_ratio[i]), float(model.stddev[i]), tops, reading
            )
        )
    return out


def scores(model: FaceModel, capture: Capture) -> np.ndarray:
    """Each frame's coefficients in sigma, (N, k), from a cleaned capture with the model's markers."""
    order = [capture.index(n) for n in model.names]
    flat = capture.frames[:, order].reshape(capture.n_frames, -1)
    return model.project(flat)
