"""Retargeting: the captured components carried onto another face with the same markers.

Each marker gets a local linear map ``A_m`` (3x3) from source-neutral offsets to target-neutral offsets, fitted by
least squares over the marker's neighbourhood (its one-ring in the layout's triangles and links, plus its
``neighbours`` nearest markers) and regularised towards the global affine fit, so that a flat or tiny
neighbourhood stays sane. Each component's displacement at that marker is mapped by ``A_m``. When the layout has
left/right pairs, ``A_m`` is averaged with the mirrored map of its mirror marker, taken in the frame of the global
orthogonal (Procrustes) fit so that a rotated or mirrored target keeps its own symmetry plane.

Exact by construction: onto the source itself the components are unchanged; onto a copy that is uniformly
scaled, rigidly moved or reflected (``x -> -x``, names kept) every ``A_m`` is that scale, rotation or reflection;
and retargeting commutes with mirroring (``retarget(mirror(model), mirror(T)) == mirror(retarget(model, T))``).
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

from puppet.capture.layout import DEFAULT_LAYOUT, FaceLayout, layout_from_json
from puppet.errors import name_list
from puppet.face.model import FaceModel, ModelError

REGULARISATION = 0.05
"""Weight of the pull towards the global affine fit, relative to the neighbourhood's mean squared offset."""


def _resolve_layout(model: FaceModel, layout: FaceLayout | None) -> FaceLayout | None:
    """The layout to use: the one given, else the model's own (metadata), else the default when names match."""
    if layout is not None:
        return layout
    data = model.metadata.get("layout") if model.metadata else None
    if isinstance(data, dict):
        try:
            found = layout_from_json(data)
        except (KeyError, TypeError, ValueError):
            found = None
        if found is not None and set(found.names) >= set(model.names):
            return found
    if set(model.names) <= set(DEFAULT_LAYOUT.names):
        return DEFAULT_LAYOUT
    return None


def _layout_maps(model: FaceModel, layout: FaceLayout | None) -> tuple[list[set[int]], np.ndarray | None, int]:
    """Per model marker: its one-ring (model indices) from the layout, its mirror (model index) and the
    symmetry axis; without a layout, empty rings and no mirror."""
    m = model.dim // 3
    rings: list[set[int]] = [set() for _ in range(m)]
    if layout is None:
        return rings, None, 0
    where = {name: i for i, name in enumerate(model.names)}
    to_model = np.array([where.get(n, -1) for n in layout.names], dtype=np.int64)
    edges = [(a, b) for a, b in layout.links]
    for tri in np.asarray(layout.triangles):
        edges += [(tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])]
    for a, b in edges:
        ia, ib = to_model[a], to_model[b]
        if ia >= 0 and ib >= 0 and ia != ib:
            rings[ia].add(int(ib))
            rings[ib].add(int(ia))
    mirror = np.arange(m)
    lmi = layout.mirror_index()
    ok = True
    for li, mi in enumerate(to_model):
        if mi < 0:
            continue
        partner = to_model[lmi[li]]
        if partner < 0:
            ok = False
            break
        mirror[mi] = partner
    return rings, (mirror if ok and layout.pairs else None), int(layout.symmetry_axis)


def _neighbourhoods(source: np.ndarray, rings: list[set[int]], k: int) -> list[np.ndarray]:
    """Each marker's neighbours: its one-ring plus its ``k`` nearest markers, ties at the k-th distance included
    (so that a symmetric face gets mirror-symmetric neighbourhoods)."""
    d = np.linalg.norm(source[:, None, :] - source[None, :, :], axis=-1)
    out = []
    for i in range(len(source)):
        order = np.argsort(d[i], kind="stable")
        order = order[order != i]
        chosen = set(rings[i])
        if k > 0 and len(order):
            kth = d[i, order[min(k, len(order)) - 1]]
            chosen |= {int(j) for j in order if d[i, j] <= kth * (1 + 1e-9) + 1e-12}
        out.append(np.array(sorted(chosen), dtype=np.int64))
    return out


def global_fits(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The global linear part ``A`` (3x3, affine least squares about the centroids) and the best orthogonal
    map ``Q`` (Procrustes, reflections allowed) taking source offsets to target offsets."""
    xs = source - source.mean(axis=0)
    ys = target - target.mean(axis=0)
    a_t, *_ = np.linalg.lstsq(xs, ys, rcond=None)
    u, _, vt = np.linalg.svd(ys.T @ xs)
    return a_t.T, u @ vt


def local_transforms(
    source: np.ndarray,
    target: np.ndarray,
    neighbourhoods: list[np.ndarray],
    mirror: np.ndarray | None = None,
    axis: int = 0,
    regularisation: float = REGULARISATION,
) -> np.ndarray:
    """Per-marker 3x3 maps ``A_m`` (M, 3, 3): ridge least squares over each neighbourhood towards the global
    affine fit, then symmetrised with the mirror marker's map when ``mirror`` is given."""
    a_glob, q = global_fits(source, target)
    out = np.empty((len(source), 3, 3))
    for i, nb in enumerate(neighbourhoods):
        dx = source[nb] - source[i]
        dy = target[nb] - target[i]
        lam = regularisation * (float(np.sum(dx * dx)) / max(len(nb), 1) + 1e-300)
        sxx = dx.T @ dx + lam * np.eye(3)
        syx = dy.T @ dx + lam * a_glob
        out[i] = np.linalg.solve(sxx.T, syx.T).T  # A sxx = syx
    if mirror is not None:
        p = np.ones(3)
        p[axis] = -1.0
        b = np.einsum("ji,mjk->mik", q, out)  # Q^T A_m: the local part once the global orientation is removed
        b = 0.5 * (b + p[:, None] * b[mirror] * p[None, :])
        out = np.einsum("ij,mjk->mik", q, b)
    return out


def retarget(
    model: FaceModel,
    target_neutral: np.ndarray,
    layout: FaceLayout | None = None,
    neighbours: int = 6,
    regularisation: float = REGULARISATION,
) -> FaceModel:
    """A face model for ``target_neutral`` (M, 3, the model's marker order) that plays from the same
    coefficients: its mean is the target and each component's displacement is mapped marker by marker.

    The stddev, explained-variance ratios and valid space are kept, so a coefficient means the same on both
    faces; components are stored as mapped displacement over stddev and are no longer orthonormal (like a
    hand-edited new face: ``reconstruct`` is exact, ``project`` is not a true least-squares fit).
    """
    if model.dim % 3:
        raise ValueError(f"a face has 3 values per marker, but the model has {model.dim}")
    m = model.dim // 3
    target = np.asarray(target_neutral, dtype=np.float64)
    if target.shape != (m, 3):
        raise ValueError(f"target neutral must be ({m}, 3) in the model's marker order, got {target.shape}")
    if not np.all(np.isfinite(target)):
        raise ValueError("target neutral has non-finite coordinates")
    source = model.mean.reshape(m, 3)
    lay = _resolve_layout(model, layout)
    rings, mirror, axis = _layout_maps(model, lay)
    nbs = _neighbourhoods(source, rings, neighbours)
    transforms = local_transforms(source, target, nbs, mirror, axis, regularisation)
    comps = model.components.reshape(model.k, m, 3)
    mapped = np.einsum("mij,kmj->kmi", transforms, comps)  # (A_m s e) / s = A_m e
    meta = copy.deepcopy(model.metadata)
    derived = meta.get("derived_from")
    meta["derived_from"] = (
        derived
        if isinstance(derived, dict)
        else {"source": meta.get("source"), "model_sha256": model.hash(), "names": model.names}
    )
    meta["retargeted_from"] = {
        "model_sha256": model.hash(),
        "neighbours": int(neighbours),
        "regularisation": float(regularisation),
        "symmetric": mirror is not None,
    }
    meta["kind"] = "retargeted"
    return FaceModel(
        target.reshape(-1).copy(),
        mapped.reshape(model.k, -1),
        model.stddev.copy(),
        model.explained_variance_ratio.copy(),
        meta,
        None if model.limits is None else model.limits.copy(),
        model.max_norm,
    )


def capture_neutral(model: FaceModel, capture, frame: int = 0) -> np.ndarray:
    """The (M, 3) neutral of ``capture`` at ``frame`` in ``model``'s marker order, for :func:`retarget`; a
    ModelError naming the capture when the frame is out of range or lacks one of the model's markers."""
    where = {n: i for i, n in enumerate(capture.names)}
    src = Path(capture.source).name if capture.source else "the capture"
    if not 0 <= frame < capture.n_frames:
        raise ModelError(f"--frame {frame} is outside {src} (0..{capture.n_frames - 1})")
    missing = [n for n in model.names if n not in where]
    if missing:
        if len(missing) == model.dim // 3:
            raise ModelError(
                f"{src} has none of the model's {model.dim // 3:,} markers ({name_list(model.names, 4)}); "
                f"its own are {name_list(capture.names, 4)}: give --model a model fitted on this layout "
                f"(facepuppet analyze {src} -o model.npz)"
            )
        raise ModelError(f"{src}: lacks {len(missing):,} of the model's markers: {name_list(missing)}")
    neutral = capture.frames[frame][[where[n] for n in model.names]]
    gaps = [n for n, p in zip(model.names, neutral, strict=True) if not np.all(np.isfinite(p))]
    if gaps:
        raise ModelError(f"{src}: frame {frame} lacks {name_list(gaps)}; choose another --frame")
    return neutral
