"""The realistic face rig: the ICT-FaceKit head, its 57 expression shapes, and where markers and landmarks sit.

A :class:`FaceRig` is a neutral mesh plus expression shapes stored as displacements; ``geometry(w)`` is the
neutral plus ``w @ deltas`` with ARKit-style weights in [0, 1]. It is the realistic face that a weight capture
(:class:`~puppet.capture.weights.WeightCapture`) plays on, and that marker and landmark captures are solved onto
(:mod:`puppet.face.rig_solve`). The shipped rig is ``data/ict_head.npz`` (centimetres, y up, z forward,
symmetric about x = 0); :func:`load_rig` reads it once.

Where the capture points sit on the head ships beside it as ``data/ict_head_markers.json``:

* ``layout39``: marker name -> vertex for the project's 39-marker layout, derived by
  :func:`derive_layout_correspondence` (``python -m puppet.face.rig`` rewrites the file);
* ``ibug68``: iBUG landmark ``"0"`` .. ``"67"`` -> vertex (the kit's own landmark vertices);
* ``mediapipe68``: iBUG landmark -> MediaPipe FaceMesh (468) index, so a MediaPipe track reaches the rig through
  the iBUG vertices. Source: the community iBUG-68 subset of the FaceMesh topology (as used by the common
  mediapipe-to-dlib conversions), checked against the MediaPipe canonical mesh aligned to the rig's landmarks
  (the test does it where ``shared/data/mesh`` is present).
"""

from __future__ import annotations

import argparse
import functools
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from puppet.capture.clean import umeyama
from puppet.capture.landmarks import IBUG_TO_MEDIAPIPE
from puppet.capture.layout import DEFAULT_LAYOUT, FaceLayout
from puppet.errors import FacepuppetError
from puppet.face.meshbind import vertex_normals
from puppet.resources import data_path

RIG_FILE = "ict_head.npz"
"""Name of the shipped rig in the data folder."""

MARKERS_SUFFIX = "_markers.json"
"""A rig file ``X.npz`` carries its marker correspondences in ``X_markers.json`` beside it."""

LOD_SUFFIX = "_lod.npz"
"""A rig file ``X.npz`` may carry a level of detail for drawing, its ``triangles`` in ``X_lod.npz`` beside it
(written by ``python -m puppet.render.lod``)."""

MARKER_SETS = ("layout39", "ibug68", "mediapipe68")
"""The correspondences :meth:`FaceRig.markers` knows."""

MEDIAPIPE_68: tuple[int, ...] = IBUG_TO_MEDIAPIPE
"""MediaPipe FaceMesh index of each iBUG landmark 0..67 (the community table; see the module docstring)."""

_REQUIRED = ("neutral", "triangles", "names", "deltas", "landmark_vertices", "rigid_vertices", "parts")


class RigError(FacepuppetError, ValueError):
    """A face rig or its marker file could not be read or used; the message names the file and says why."""


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class FaceRig:
    """A blendshape face rig: ``neutral`` (V, 3) float32, ``triangles`` (T, 3), ``names`` of the R shapes,
    ``deltas`` (R, V, 3) float32 displacements from the neutral, ``parts`` (name -> first and last vertex,
    inclusive), the 68 iBUG ``landmark_vertices``, the ``rigid_vertices`` (skull only) and the length ``units``.
    ``correspondences`` holds the marker sets read from the rig's ``*_markers.json`` (see :meth:`markers`).
    Arrays are read-only: the rig is loaded once and shared.
    """

    neutral: np.ndarray
    triangles: np.ndarray
    names: tuple[str, ...]
    deltas: np.ndarray
    parts: dict[str, tuple[int, int]]
    landmark_vertices: np.ndarray
    rigid_vertices: np.ndarray
    units: str = "cm"
    source: str | None = None
    correspondences: dict[str, dict[str, int]] = field(default_factory=dict)
    lod_triangles: np.ndarray | None = None
    """The triangles of a level of detail over the same vertices (``*_lod.npz``), or None."""

    def __post_init__(self) -> None:
        where = self.source or "<rig>"
        neutral = np.asarray(self.neutral, dtype=np.float32)
        if neutral.ndim != 2 or neutral.shape[1] != 3:
            raise RigError(f"neutral must be (V, 3), got {neutral.shape}", file=where)
        v = len(neutral)
        names = tuple(str(n) for n in self.names)
        deltas = np.asarray(self.deltas, dtype=np.float32)
        if deltas.shape != (len(names), v, 3):
            raise RigError(f"deltas must be ({len(names)}, {v}, 3), got {deltas.shape}", file=where)
        if len(set(names)) != len(names):
            raise RigError("duplicate shape names", file=where)
        index_arrays = {}
        for key in ("triangles", "landmark_vertices", "rigid_vertices"):
            a = np.asarray(getattr(self, key))
            if a.size and (not np.issubdtype(a.dtype, np.integer) or a.min() < 0 or a.max() >= v):
                raise RigError(f"{key} must be vertex indices in [0, {v})", file=where)
            index_arrays[key] = a.astype(np.int64)
        if index_arrays["triangles"].ndim != 2 or index_arrays["triangles"].shape[1] != 3:
            raise RigError(f"triangles must be (T, 3), got {index_arrays['triangles'].shape}", file=where)
        parts = {}
        for name, span in dict(self.parts).items():
            first, last = (int(x) for x in span)
            if not 0 <= first <= last < v:
                raise RigError(f"part {name!r} spans [{first}, {last}], outside the {v} vertices", file=where)
            parts[str(name)] = (first, last)
        correspondences = {
            str(k): {str(n): int(i) for n, i in dict(m).items()} for k, m in self.correspondences.items()
        }
        for key in ("layout39", "ibug68"):
            bad = [n for n, i in correspondences.get(key, {}).items() if not 0 <= i < v]
            if bad:
                raise RigError(f"{key} puts {', '.join(bad[:5])} on no vertex of the rig", file=where)
        for key, value in (
            ("neutral", _ro(neutral)),
            ("names", names),
            ("deltas", _ro(deltas)),
            ("parts", parts),
            *((k, _ro(a)) for k, a in index_arrays.items()),
            ("correspondences", correspondences),
        ):
            object.__setattr__(self, key, value)

    # ------------------------------------------------------------------------------------------------- loading

    @classmethod
    def load(cls, path: str | Path) -> FaceRig:
        """Read a rig ``.npz`` (the keys of ``data/ict_head.npz``) and its ``*_markers.json`` when present."""
        path = Path(path)
        if not path.is_file():
            raise RigError("no such face rig file", file=path, fix=f"the shipped rig is {RIG_FILE}")
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = [k for k in _REQUIRED if k not in data.files]
                if missing:
                    raise RigError(f"not a face rig: it lacks {', '.join(missing)}", file=path)
                arrays = {k: data[k] for k in _REQUIRED}
                units = str(data["units"]) if "units" in data.files else "cm"
            parts = json.loads(str(arrays.pop("parts")))
            if not isinstance(parts, dict):
                raise ValueError("parts is not a JSON object")
        except RigError:
            raise
        except (OSError, ValueError, KeyError, json.JSONDecodeError) as exc:
            raise RigError(f"not a readable face rig ({type(exc).__name__}: {exc})", file=path) from None
        sidecar = path.with_name(path.stem + MARKERS_SUFFIX)
        correspondences = read_markers(sidecar) if sidecar.is_file() else {}
        lod = read_lod(path.with_name(path.stem + LOD_SUFFIX), len(arrays["neutral"]))
        return cls(
            neutral=arrays["neutral"],
            triangles=arrays["triangles"],
            names=tuple(str(n) for n in arrays["names"]),
            deltas=arrays["deltas"],
            parts=parts,
            landmark_vertices=arrays["landmark_vertices"],
            rigid_vertices=arrays["rigid_vertices"],
            units=units,
            source=str(path),
            correspondences=correspondences,
            lod_triangles=lod,
        )

    # ------------------------------------------------------------------------------------------------- queries

    @property
    def n_vertices(self) -> int:
        """Number of mesh vertices V."""
        return int(self.neutral.shape[0])

    @property
    def n_shapes(self) -> int:
        """Number of expression shapes R."""
        return len(self.names)

    @functools.cached_property
    def moving(self) -> np.ndarray:
        """(V,) bool: the vertices that some expression moves (by more than 1e-6 of the rig's units)."""
        return _ro((np.abs(self.deltas) > 1e-6).any(axis=(0, 2)))

    @functools.cached_property
    def gram(self) -> np.ndarray:
        """(R, R) float64: the shapes' inner products ``B B^T`` over every vertex, the metric the rig-space PCA
        (:func:`puppet.face.fit.fit_rig_space`) and its scores work in; worked out once per rig."""
        B = np.asarray(self.deltas, dtype=np.float64).reshape(self.n_shapes, -1)
        return _ro(B @ B.T)

    @functools.cached_property
    def shape_sizes(self) -> np.ndarray:
        """(R,) how far each shape moves the face at full weight: its largest vertex displacement."""
        return _ro(np.linalg.norm(np.asarray(self.deltas, dtype=np.float64), axis=2).max(axis=1))

    def index(self, name: str) -> int:
        """Index of a shape by name (``KeyError`` listing the names when it is absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no shape {name!r}; shapes are {', '.join(self.names)}") from None

    def part(self, name: str) -> np.ndarray:
        """The vertex indices of one part (``KeyError`` listing the parts when it is absent)."""
        if name not in self.parts:
            raise KeyError(f"no part {name!r}; parts are {', '.join(self.parts)}")
        first, last = self.parts[name]
        return np.arange(first, last + 1)

    def geometry(self, weights: np.ndarray) -> np.ndarray:
        """The mesh for weights (R,) -> (V, 3), or (N, R) -> (N, V, 3): the neutral plus ``weights @ deltas``
        (float32, in the rig's units). Weights are used as given (the rig's range is [0, 1])."""
        w = np.asarray(weights, dtype=np.float32)
        if w.ndim not in (1, 2) or w.shape[-1] != self.n_shapes:
            raise RigError(f"weights must be ({self.n_shapes},) or (N, {self.n_shapes}), got {w.shape}")
        flat = w.reshape(-1, self.n_shapes) @ self.deltas.reshape(self.n_shapes, -1)
        out = flat.reshape(-1, self.n_vertices, 3) + self.neutral
        return out[0] if w.ndim == 1 else out

    def basis(self, vertices: np.ndarray | list[int] | None = None) -> np.ndarray:
        """The shapes' displacements at ``vertices`` (all when None) as an (R, 3 * len(vertices)) float32 matrix,
        each row laid out ``x1 y1 z1 x2 ...``: the linear map from weights to those vertices' motion."""
        if vertices is None:
            return self.deltas.reshape(self.n_shapes, -1)
        idx = np.asarray(vertices, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_vertices):
            raise RigError(f"vertex indices must be in [0, {self.n_vertices})")
        return self.deltas[:, idx].reshape(self.n_shapes, -1)

    def markers(self, layout: str = "layout39") -> dict[str, int]:
        """Where a capture's points sit on the rig, name -> vertex: ``layout39`` (the 39-marker layout's names),
        ``ibug68`` (``"0"`` .. ``"67"``, the landmark vertices) or ``mediapipe68`` (MediaPipe FaceMesh index as a
        string -> the vertex of its iBUG landmark)."""
        if layout == "ibug68":
            return {str(i): int(v) for i, v in enumerate(self.landmark_vertices)}
        if layout == "mediapipe68":
            table = self.correspondences.get("mediapipe68") or {str(i): m for i, m in enumerate(MEDIAPIPE_68)}
            return {str(int(table[str(i)])): int(v) for i, v in enumerate(self.landmark_vertices)}
        if layout == "layout39":
            found = self.correspondences.get("layout39")
            if not found:
                raise RigError(
                    "this rig has no layout39 marker correspondence",
                    file=self.source,
                    fix="derive one with puppet.face.rig.derive_layout_correspondence(rig)",
                )
            return dict(found)
        raise KeyError(f"no marker set {layout!r}; marker sets are {', '.join(MARKER_SETS)}")


@functools.lru_cache(maxsize=1)
def load_rig() -> FaceRig:
    """The shipped ICT-FaceKit rig (``data/ict_head.npz`` and its markers), read once and shared."""
    return FaceRig.load(data_path(RIG_FILE))


# ----------------------------------------------------------------------------------------------- marker files


def read_lod(path: str | Path, n_vertices: int) -> np.ndarray | None:
    """A rig's level of detail: the ``triangles`` (T, 3) of ``path`` when the file is there, None when not."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            tris = np.asarray(data["triangles"], dtype=np.int64).reshape(-1, 3)
    except (OSError, ValueError, KeyError) as exc:
        raise RigError(f"not a readable level of detail ({type(exc).__name__}: {exc})", file=path) from None
    if len(tris) and (tris.min() < 0 or tris.max() >= n_vertices):
        raise RigError(f"a level-of-detail triangle names a vertex outside the rig's {n_vertices}", file=path)
    return _ro(tris.astype(np.int32))


def read_markers(path: str | Path) -> dict[str, dict[str, int]]:
    """Read a rig's marker correspondences (``{"layout39": {name: vertex}, "ibug68": ..., "mediapipe68": ...}``;
    other top-level keys, such as ``about``, are ignored)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(data, dict):
            raise ValueError("the file is not a JSON object")
        out = {}
        for key in MARKER_SETS:
            if key in data:
                if not isinstance(data[key], dict):
                    raise ValueError(f"{key} is not an object of name: index")
                out[key] = {str(k): int(v) for k, v in data[key].items()}
        if "mediapipe68" in out and set(out["mediapipe68"]) != {str(i) for i in range(68)}:
            raise ValueError("mediapipe68 must give a FaceMesh index for each iBUG landmark 0..67")
    except (OSError, ValueError, TypeError) as exc:
        raise RigError(f"not a readable marker file ({exc})", file=path) from None
    return out


def markers_json(rig: FaceRig, layout: FaceLayout = DEFAULT_LAYOUT) -> dict:
    """The content of a rig's ``*_markers.json``: the derived layout39, the rig's ibug68 and the mediapipe68
    table, with an ``about`` line for each."""
    return {
        "about": {
            "layout39": "layout marker -> rig vertex, from puppet.face.rig.derive_layout_correspondence",
            "ibug68": "iBUG landmark 0..67 -> rig vertex (the rig's landmark_vertices)",
            "mediapipe68": "iBUG landmark 0..67 -> MediaPipe FaceMesh index (the community iBUG-68 subset)",
        },
        "layout39": derive_layout_correspondence(rig, layout),
        "ibug68": {str(i): int(v) for i, v in enumerate(rig.landmark_vertices)},
        "mediapipe68": {str(i): int(m) for i, m in enumerate(MEDIAPIPE_68)},
    }


# --------------------------------------------------------------------------------- the layout's correspondence

_MIDLINE_TOL = 1e-3
"""|x| (rig units) under which a vertex counts as on the symmetry plane."""


def _edge_graph(points: np.ndarray, triangles: np.ndarray, n: int) -> coo_matrix:
    """The mesh's edges as a symmetric sparse graph weighted by edge length."""
    a = triangles[:, [0, 1, 2]].ravel()
    b = triangles[:, [1, 2, 0]].ravel()
    length = np.linalg.norm(points[a] - points[b], axis=1)
    return coo_matrix((np.r_[length, length], (np.r_[a, b], np.r_[b, a])), shape=(n, n)).tocsr()


def _surface_path(graph, stops: list[int]) -> np.ndarray:
    """The vertices of the shortest edge path through ``stops`` in order (a landmark contour on the surface)."""
    out = [stops[0]]
    for a, b in zip(stops[:-1], stops[1:], strict=True):
        _, pred = dijkstra(graph, indices=a, return_predecessors=True)
        step, seg = b, []
        while step != a:
            if step < 0:
                raise RigError(f"no surface path between vertices {a} and {b}")
            seg.append(int(step))
            step = pred[step]
        out.extend(reversed(seg))
    return np.array(out, dtype=np.int64)


def _outer_profile(points: np.ndarray, face: np.ndarray) -> np.ndarray:
    """The face's outer midline profile: of the vertices on the symmetry plane, the most forward in each 1.5 mm
    band of height (the inner lip surface and the mouth bag lie behind it)."""
    mid = face[np.abs(points[face, 0]) < _MIDLINE_TOL]
    bands = np.floor(points[mid, 1] / 0.15).astype(np.int64)
    return np.array([mid[bands == b][np.argmax(points[mid[bands == b], 2])] for b in np.unique(bands)])


def derive_layout_correspondence(rig: FaceRig, layout: FaceLayout = DEFAULT_LAYOUT) -> dict[str, int]:
    """Place each of the layout's markers on a vertex of the rig's ``face`` part (marker name -> vertex).

    1. Anchors found on the head: the nose tip (most forward face vertex), the nasion (least forward point of
       the outer midline profile between the nose tip and the inner brows); walking the profile down from the
       lower lip (iBUG 57) to the bottom of the chin (iBUG 8), the mentolabial sulcus (where it stops running
       back) and the pogonion (the most forward point after it); and from the iBUG landmarks the outer upper
       and lower lip centres (51, 57), the mouth corners (48, 54), the inner brow ends (21, 22) and the eye
       centres (the mean of 36-41 and of 42-47; iBUG's "right" features lie at x < 0, the subject's right).
    2. A similarity (Umeyama) takes the layout's neutral (mm) onto those anchors (cm), the layout's eye centre
       being the mean of its EYE_UPPER and EYE_LOWER markers.
    3. Each marker takes a vertex: anchored markers their anchor; lip, brow and eye markers the vertex nearest
       their aligned position on the shortest edge path, over the forward-facing skin, through the iBUG contour
       of their feature (outer upper lip 54-51, outer lower lip 54-57, brow 22-26, upper lid 42-45, lower lid
       45-42), so lips sit on the lip edges and lid markers on the lid margins;
       midline markers the nearest outer-profile vertex; the rest the nearest face vertex.
    4. Only midline and left markers are placed so; each right marker takes the vertex nearest the mirror of
       its left partner's, so pairs are mirrored as exactly as the mesh is.
    """
    pts = rig.neutral.astype(np.float64)
    face = rig.part("face")
    lm = rig.landmark_vertices
    lmp = pts[lm]
    profile = _outer_profile(pts, face)

    def profile_pick(lo: float, hi: float, most_forward: bool) -> int:
        sel = profile[(pts[profile, 1] > lo) & (pts[profile, 1] < hi)]
        if not len(sel):
            raise RigError(f"no midline profile vertex between heights {lo:.2f} and {hi:.2f}", file=rig.source)
        return int(sel[np.argmax(pts[sel, 2])] if most_forward else sel[np.argmin(pts[sel, 2])])

    nose_tip = int(face[np.argmax(pts[face, 2])])
    brow_y = lmp[[21, 22], 1].mean()
    nasion = profile_pick(pts[nose_tip, 1], brow_y, most_forward=False)
    # below the lower lip the profile runs back into the sulcus, forward to the chin's point, back to iBUG 8
    chin = profile[(pts[profile, 1] < lmp[57, 1]) & (pts[profile, 1] > lmp[8, 1])]
    chin = chin[np.argsort(-pts[chin, 1])]
    depth = pts[chin, 2]
    turns = np.flatnonzero(np.diff(depth) >= 0)
    if len(chin) < 3 or not len(turns):
        raise RigError("no chin found on the midline profile below the lower lip", file=rig.source)
    sulcus = int(chin[turns[0]])
    pogonion = int(chin[turns[0] + np.argmax(depth[turns[0] :])])
    anchored = {
        "NOSE_TIP": nose_tip,
        "NOSE_BRIDGE": nasion,
        "CHIN": pogonion,
        "CHIN_UPPER": sulcus,
        "LIP_UPPER_C": int(lm[51]),
        "LIP_LOWER_C": int(lm[57]),
        "MOUTH_CORNER_L": int(lm[54]),
        "MOUTH_CORNER_R": int(lm[48]),
        "BROW_IN_L": int(lm[22]),
        "BROW_IN_R": int(lm[21]),
    }
    known = [n for n in anchored if n in layout.names]
    src = [layout.neutral[layout.index(n)] for n in known]
    dst = [pts[anchored[n]] for n in known]
    for side, eye in (("L", slice(42, 48)), ("R", slice(36, 42))):
        pair = [f"EYE_UPPER_{side}", f"EYE_LOWER_{side}"]
        if all(n in layout.names for n in pair):
            src.append(layout.neutral[layout.indices(pair)].mean(axis=0))
            dst.append(lmp[eye].mean(axis=0))
    if len(src) < 4:
        raise RigError("the layout shares too few anchor markers with the rig to be aligned onto it")
    scale, rot, shift = umeyama(np.array(src), np.array(dst))
    aligned = layout.neutral @ rot.T * scale + shift

    # contours run over the forward-facing skin only: the face part also holds the lids' and lips' inner sides
    face_set = np.zeros(rig.n_vertices, dtype=bool)
    face_set[face] = True
    tris = rig.triangles[face_set[rig.triangles].all(axis=1)]
    skin = face_set & (vertex_normals(pts, tris)[:, 2] > 0.0)
    skin[lm] = True
    graph = _edge_graph(pts, tris[skin[tris].all(axis=1)], rig.n_vertices)
    contours = {
        "LIP_UPPER": _surface_path(graph, [int(lm[i]) for i in (54, 53, 52, 51)]),
        "LIP_LOWER": _surface_path(graph, [int(lm[i]) for i in (54, 55, 56, 57)]),
        "BROW": _surface_path(graph, [int(lm[i]) for i in (22, 23, 24, 25, 26)]),
        "EYE_UPPER": _surface_path(graph, [int(lm[i]) for i in (42, 43, 44, 45)]),
        "EYE_LOWER": _surface_path(graph, [int(lm[i]) for i in (45, 46, 47, 42)]),
    }
    from scipy.spatial import cKDTree  # here: scipy.spatial is slow to import

    face_tree = cKDTree(pts[face])

    def nearest(candidates: np.ndarray, p: np.ndarray) -> int:
        return int(candidates[np.argmin(np.linalg.norm(pts[candidates] - p, axis=1))])

    out: dict[str, int] = {}
    mirror = layout.mirror_index()
    for i, name in enumerate(layout.names):
        if mirror[i] != i and layout.neutral[i, layout.symmetry_axis] < 0:
            continue  # a right marker: placed from its left partner below
        if name in anchored:
            out[name] = anchored[name]
            continue
        base = name.rstrip("0123456789")
        base = base[:-2] if base.endswith(("_L", "_R")) else base
        feature = "BROW" if base.startswith("BROW_") else base
        if feature in contours:
            out[name] = nearest(contours[feature], aligned[i])
        elif mirror[i] == i:
            out[name] = nearest(profile, aligned[i])
        else:
            out[name] = int(face[face_tree.query(aligned[i])[1]])
    for i, name in enumerate(layout.names):
        if name in out:
            continue
        partner = pts[out[layout.names[mirror[i]]]].copy()
        partner[0] *= -1.0
        out[name] = anchored.get(name, int(face[face_tree.query(partner)[1]]))
    if len(set(out.values())) != len(out):
        raise RigError("two layout markers fell on one rig vertex", file=rig.source)
    return {n: out[n] for n in layout.names}


def write_markers(rig: FaceRig, path: str | Path, layout: FaceLayout = DEFAULT_LAYOUT) -> Path:
    """Write :func:`markers_json` for ``rig`` to ``path`` (the shipped file is ``data/ict_head_markers.json``)."""
    path = Path(path)
    path.write_text(json.dumps(markers_json(rig, layout), indent=1) + "\n", encoding="utf-8")
    return path


def main(argv: list[str] | None = None) -> int:
    """``python -m puppet.face.rig [-o PATH]``: derive the shipped rig's marker file and write it."""
    parser = argparse.ArgumentParser(prog="python -m puppet.face.rig", description=main.__doc__)
    default = data_path(Path(RIG_FILE).stem + MARKERS_SUFFIX)
    parser.add_argument("-o", "--output", type=Path, default=default, help=f"where to write (default {default})")
    args = parser.parse_args(argv)
    write_markers(FaceRig.load(data_path(RIG_FILE)), args.output)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
