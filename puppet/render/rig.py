"""The shipped ICT-FaceKit head as a rig face: its triangles and parts, and the geometry the renderer reads off it.

A rig face (``metadata["rig"]``, see :func:`rig_info`) is a mesh face over every vertex of the shipped rig
(``data/<name>.npz``: ``neutral``, ``triangles``, ``parts``, ``landmark_vertices``). The kit's parts are
vertex ranges (face, head and neck, mouth socket, gums and tongue, teeth, eyeballs, eyelashes and the transparent
helper layers); what the renderer needs beyond them is found here, in numpy on the rest face:

* each eyeball is two closed shells (two pieces of the triangle graph): the outer one, whose front bulges into
  the cornea, and the inner one, whose front cap is the iris dish with the pupil sunk in it. :func:`eye_geometry`
  fits the eye's centre and gaze axis and where the iris and pupil end (angles from the axis);
* each eyelash card is a grid of quads from the lid margin outwards: :func:`lash_coordinates` gives every lash
  vertex a coordinate along the lid (arc length) and from root (0) to tip (1), for strands drawn on the cards;
* :func:`face_box` is the box the camera frames: jaw line to jaw line, chin to a little above the brows.

No OpenGL here; :mod:`puppet.render.paint` turns the parts into materials and :mod:`puppet.render.gl` draws them.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, shortest_path

from puppet.face.model import FaceModel

__all__ = [
    "EyeGeometry",
    "RigData",
    "eye_geometry",
    "face_box",
    "lash_coordinates",
    "load_rig",
    "part_index",
    "rig_info",
    "unit_mm",
]

_UNIT_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


@dataclass(frozen=True, eq=False)
class RigData:
    """The shipped rig's topology: ``triangles`` (T, 3), ``parts`` (name -> inclusive vertex range, in the file's
    order), the 68 iBUG ``landmarks`` as vertex indices and its vertex count."""

    name: str
    n_vertices: int
    triangles: np.ndarray
    parts: dict[str, tuple[int, int]]
    landmarks: np.ndarray
    lod: np.ndarray | None = None
    """The triangles of the rig's level of detail (:mod:`puppet.render.lod`), over the same vertices; None when
    the rig ships none."""


@functools.lru_cache(maxsize=4)
def load_rig(name: str = "ict_head") -> RigData:
    """The renderer's view of the shipped rig ``data/<name>.npz`` (cached; every face of the same rig shares it),
    taken from the one loaded :class:`~puppet.face.rig.FaceRig`, so the file is read once."""
    from puppet.face.rig import FaceRig
    from puppet.face.rig import load_rig as load_face_rig
    from puppet.resources import data_path

    rig = load_face_rig() if name == "ict_head" else FaceRig.load(data_path(f"{name}.npz"))
    return RigData(
        name=name,
        n_vertices=int(rig.n_vertices),
        triangles=np.asarray(rig.triangles, dtype=np.int64).reshape(-1, 3),
        parts={str(k): (int(v[0]), int(v[1])) for k, v in rig.parts.items()},
        landmarks=np.asarray(rig.landmark_vertices, dtype=np.int64),
        lod=None if rig.lod_triangles is None else np.asarray(rig.lod_triangles, dtype=np.int64).reshape(-1, 3),
    )


def rig_info(model: FaceModel) -> dict | None:
    """A rig face's ``metadata["rig"]`` (name, shapes, parts, units), or None for any other face."""
    meta = model.metadata or {}
    rig = meta.get("rig")
    return rig if meta.get("kind") == "mesh" and isinstance(rig, Mapping) else None


def unit_mm(units: str | None) -> float:
    """Millimetres per model unit ("mm", "cm" or "m"; anything else counts as mm)."""
    return _UNIT_MM.get(str(units or "mm").lower(), 1.0)


def part_index(parts: Mapping[str, tuple[int, int]], n_vertices: int) -> tuple[list[str], np.ndarray]:
    """The part names and, per vertex, the index of its part in that list (-1 for a vertex in no part)."""
    names = list(parts)
    out = np.full(n_vertices, -1, dtype=np.int64)
    for i, name in enumerate(names):
        a, b = parts[name]
        out[max(a, 0) : min(b, n_vertices - 1) + 1] = i
    return names, out


def _pieces(triangles: np.ndarray, first: int, last: int) -> np.ndarray:
    """Connected-piece label of each vertex ``first..last`` over the triangles lying wholly in that range."""
    n = last - first + 1
    inside = np.all((triangles >= first) & (triangles <= last), axis=1)
    t = triangles[inside] - first
    rows, cols = t.ravel(), np.roll(t, -1, axis=1).ravel()
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def _sphere(points: np.ndarray) -> tuple[np.ndarray, float]:
    """The least-squares sphere (centre, radius) through points (N, 3)."""
    a = np.c_[2.0 * points, np.ones(len(points))]
    sol = np.linalg.lstsq(a, np.sum(points * points, axis=1), rcond=None)[0]
    centre = sol[:3]
    return centre, float(np.sqrt(max(sol[3] + centre @ centre, 1e-12)))


@dataclass(frozen=True)
class EyeGeometry:
    """One eyeball of the rest face: ``outer`` (the shell with the cornea bulge) and ``inner`` (the eyeball with
    the iris cap) as vertex indices, the ``centre``, the unit gaze ``axis``, the ``radius`` of the outer shell,
    and the angles (degrees from the axis) where the iris and the pupil end."""

    outer: np.ndarray
    inner: np.ndarray
    centre: np.ndarray
    axis: np.ndarray
    radius: float
    iris_deg: float
    pupil_deg: float

    def polar(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(angle from the axis in degrees, azimuth about it in radians) of points (N, 3)."""
        d = np.asarray(points, dtype=np.float64) - self.centre
        dist = np.maximum(np.linalg.norm(d, axis=1), 1e-12)
        theta = np.degrees(np.arccos(np.clip(d @ self.axis / dist, -1.0, 1.0)))
        e1 = np.cross([0.0, 1.0, 0.0], self.axis)
        e1 /= max(np.linalg.norm(e1), 1e-12)  # towards the subject's left seen from the front...
        e2 = np.cross(self.axis, e1)  # ...and up
        return theta, np.arctan2(d @ e2, d @ e1)


def eye_geometry(rest: np.ndarray, triangles: np.ndarray, first: int, last: int) -> EyeGeometry | None:
    """The eye of an eyeball part (vertices ``first..last``): its two shells told apart by connectivity, the
    centre from the outer shell's back half, the gaze axis towards the cornea bulge, the iris edge where the
    inner shell's front cap drops back to the eyeball and the pupil where the cap's dish steps down (None when the
    part is not two shells)."""
    labels = _pieces(triangles, first, last)
    if labels.max() != 1:
        return None
    idx = np.arange(first, last + 1)
    pts = rest[idx]
    mid = pts.mean(axis=0)
    spread = [np.linalg.norm(pts[labels == j] - mid, axis=1).mean() for j in (0, 1)]
    outer_label = int(np.argmax(spread))
    outer, inner = idx[labels == outer_label], idx[labels != outer_label]
    po, pi = rest[outer], rest[inner]
    # the back half of the outer shell is a plain sphere; the bulge in front of it is the cornea
    centre, radius = _sphere(po[po[:, 2] < np.median(po[:, 2])])
    excess = np.linalg.norm(po - centre, axis=1) - radius
    bulge = po[excess > 0.5 * excess.max()]
    axis = bulge.mean(axis=0) - centre
    axis /= max(np.linalg.norm(axis), 1e-12)
    geo = EyeGeometry(outer, inner, centre, axis, radius, 0.0, 0.0)
    theta, _ = geo.polar(pi)
    dist = np.linalg.norm(pi - centre, axis=1)
    back = float(np.median(dist[theta > 60.0])) if np.any(theta > 60.0) else float(dist.min())
    # per 1-degree band of the inner shell, its nearest and farthest points from the centre: the iris cap stands
    # out in front of the eyeball, and its rim is where the band's nearest point drops back to the eyeball
    bands = np.arange(60)
    which = np.minimum(theta.astype(np.int64), 60)
    near, far = np.full(60, np.nan), np.full(60, np.nan)
    for b in np.unique(which[which < 60]):
        near[b], far[b] = dist[which == b].min(), dist[which == b].max()
    peak = int(np.nanargmax(far))
    low = np.flatnonzero((bands > peak) & (near < back + 0.5 * (far[peak] - back)))
    iris = float(bands[low[0]]) - 0.5 if len(low) else 25.0
    # the pupil: the biggest step up of the bands' nearest points within the inner half of the iris (the rim of the
    # sunk dish), and a degree more to cover the dish's wall
    steps = np.diff(near[: max(int(0.5 * iris), 2) + 1])
    pupil = float(np.nanargmax(steps) + 2) if np.any(steps > 0) else 0.35 * iris
    pupil = float(np.clip(pupil, 0.2 * iris, 0.5 * iris))
    return EyeGeometry(outer, inner, centre, axis, radius, iris, pupil)


def _card_grid(tris: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]] | None:
    """(row, column) of each vertex of a card that is a quad grid cut into triangles, and its two long sides
    (vertex indices in column order); None when it is not one. The grid's border is one loop of ``2 (rows +
    columns) - 4`` vertices; its corners are where that loop's vertices touch the fewest triangles."""
    t = np.asarray(tris, dtype=np.int64).reshape(-1, 3)
    edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    uniq, counts = np.unique(edges, axis=0, return_counts=True)
    border = uniq[counts == 1]
    nbr: dict[int, list[int]] = {}
    for a, b in border:
        nbr.setdefault(int(a), []).append(int(b))
        nbr.setdefault(int(b), []).append(int(a))
    if not nbr or any(len(v) != 2 for v in nbr.values()):
        return None
    loop = [next(iter(nbr))]
    while len(loop) <= len(nbr):
        step = [v for v in nbr[loop[-1]] if len(loop) < 2 or v != loop[-2]][0]
        if step == loop[0]:
            break
        loop.append(step)
    total = (len(loop) + 4) / 2.0  # rows + columns
    disc = total * total - 4.0 * n
    if len(loop) != len(nbr) or disc < 0:
        return None
    rows = int(round((total - np.sqrt(disc)) / 2.0))
    cols = n // max(rows, 1)
    if rows < 2 or rows * cols != n or 2 * (rows + cols) - 4 != len(loop):
        return None
    touch = np.bincount(t.ravel(), minlength=n)
    ring = np.array(loop)
    corners = np.array([0, cols - 1, cols + rows - 2, 2 * cols + rows - 3])
    off = int(np.argmin([touch[ring[(corners + o) % len(ring)]].sum() for o in range(len(ring))]))
    ring = np.roll(ring, -off)
    long_a = ring[:cols]
    long_b = ring[cols + rows - 2 : 2 * cols + rows - 2]
    end = ring[cols - 1 : cols + rows - 1]
    graph = coo_matrix((np.ones(len(uniq)), (uniq[:, 0], uniq[:, 1])), shape=(n, n)).tocsr()
    row = shortest_path(graph, directed=False, unweighted=True, indices=long_a).min(axis=0)
    col = shortest_path(graph, directed=False, unweighted=True, indices=end).min(axis=0)
    if row.max() != rows - 1 or col.max() != cols - 1:
        return None
    return row, (cols - 1) - col, [long_a, long_b]


def lash_coordinates(
    rest: np.ndarray, triangles: np.ndarray, first: int, last: int, eye: EyeGeometry
) -> np.ndarray:
    """(N, 3) per lash vertex ``first..last``: arc length along the lid (model units), 0 at the root to 1 at the
    tip of its card, and the card's number from 1 (each card is one piece of the triangle graph), negative on the
    lower lid's cards. A card that is a quad grid (the kit's are 19 x 6) is read by its rows and columns, so the
    strands follow its columns; any other by the distance from the eye's centre and the angle about its axis."""
    labels = _pieces(triangles, first, last)
    pts = rest[first : last + 1]
    _, azimuth = eye.polar(pts)
    dist = np.linalg.norm(pts - eye.centre, axis=1)
    inside = np.all((triangles >= first) & (triangles <= last), axis=1)
    tris = triangles[inside] - first
    out = np.zeros((len(pts), 3))
    for card in range(labels.max() + 1):
        m = np.flatnonzero(labels == card)
        mean = np.angle(np.exp(1j * azimuth[m]).mean())
        out[m, 2] = (card + 1) * (1.0 if mean > 0 else -1.0)
        local = np.full(len(pts), -1, dtype=np.int64)
        local[m] = np.arange(len(m))
        grid = _card_grid(local[tris[np.all(local[tris] >= 0, axis=1)]], len(m))
        if grid is None:
            lo, hi = dist[m].min(), dist[m].max()
            out[m, 1] = (dist[m] - lo) / max(hi - lo, 1e-9)
            out[m, 0] = (mean + np.angle(np.exp(1j * (azimuth[m] - mean)))) * eye.radius
            continue
        row, col, sides = grid
        # the root is the long side nearer the eye: rows count from it, and the arc length runs along it
        near = [float(dist[m[s]].mean()) for s in sides]
        root = sides[int(np.argmin(near))]
        if near[0] > near[1]:
            row = row.max() - row
        root_pts = pts[m[root]]
        root_col = col[root].astype(np.int64)
        arc = np.zeros(len(root))
        order = np.argsort(root_col)
        arc[order[1:]] = np.cumsum(np.linalg.norm(np.diff(root_pts[order], axis=0), axis=1))
        along = np.zeros(int(col.max()) + 1)
        along[root_col] = arc
        out[m, 0] = along[col.astype(np.int64)]
        out[m, 1] = row / max(row.max(), 1)
    return out


def face_box(rest: np.ndarray, landmarks: np.ndarray, units: str | None = "cm") -> tuple[np.ndarray, np.ndarray]:
    """The box a camera frames a rig face by: the whole head above the chin (the skull, the ears, a fox's ear
    tips), from below the chin (room for the jaw to open) to the top, at least the jaw line's width, and the
    depth from the jaw's corners to the nose tip (from the 68 iBUG landmark vertices)."""
    rest = np.asarray(rest, dtype=np.float64)
    lm = rest[np.asarray(landmarks, dtype=np.int64)]
    jaw = lm[0:17]
    cm = 10.0 / unit_mm(units)
    bottom = lm[8, 1] - 1.2 * cm
    head = rest[rest[:, 1] >= bottom]
    lo = np.array([min(jaw[:, 0].min(), head[:, 0].min()), bottom, head[:, 2].min()])
    hi = np.array(
        [max(jaw[:, 0].max(), head[:, 0].max()), head[:, 1].max(), max(lm[27:36, 2].max(), head[:, 2].max())]
    )
    return lo, hi
