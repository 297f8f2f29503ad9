"""The face surface as linear operators on the markers: Loop subdivision, tangent frames and the render bases.

Loop subdivision is linear in the control points, so a whole subdivision hierarchy folds into one sparse matrix
``S`` (V_sub x M): the subdivided mean is ``S @ mean`` and each subdivided component is ``S @ (s_i e_i)``, and the
GPU blends 50,000 vertices with the same ``f + sum_i c_i s_i e_i`` it uses for the 39 markers. The tangent
operators ``G_u, G_v`` (least-squares gradients over each vertex's one-ring, fitted on the mean face) are linear
too, so the GPU blends tangents like positions and the per-frame normal ``(G_u V) x (G_v V)`` needs no
linearisation and no CPU work. By default (:class:`FaceMesh`) the operator is Loop's limit surface made to pass
through the markers, ``L_fine S inv(L_0)``, still one linear map. No GL here.

Vertex counts: each level multiplies the triangles by four. The default 56-triangle face has 39, 134, 492, 1880,
7344, 29024 and 115392 vertices at levels 0-6; :func:`levels_for_vertices` picks the level whose count is closest
in ratio to a target, so the benchmark's "50,000-vertex face" is level 5 (29,024 vertices, 57,344 triangles).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp

from puppet.capture.layout import DEFAULT_LAYOUT, FaceLayout, layout_from_json
from puppet.diskcache import cached_arrays
from puppet.face.meshbind import vertex_normals
from puppet.face.model import FaceModel
from puppet.render.rig import RigData, face_box, load_rig

__all__ = [
    "FaceMesh",
    "edge_table",
    "levels_for_vertices",
    "limit_matrix",
    "resolve_layout",
    "subdivided_counts",
    "subdivision_matrix",
    "tangent_operators",
    "vertex_normals",
]


# ---------------------------------------------------------------------------------------------------- topology
def edge_table(triangles: np.ndarray, n_vertices: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique undirected edges of a triangle mesh: ``edges`` (E, 2) sorted, the edge of each triangle side
    ``tri_edges`` (T, 3) (side j joins corners j and j + 1) and the vertex ``opposite`` (E, 2) each edge faces
    (-1 on a boundary edge). Raises ValueError on a non-manifold edge (more than two triangles)."""
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    a = tris.ravel()
    b = np.roll(tris, -1, axis=1).ravel()
    c = np.roll(tris, -2, axis=1).ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    if np.any(lo == hi):
        raise ValueError("degenerate triangle (a repeated vertex)")
    key = lo * n_vertices + hi
    uniq, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    if counts.size and counts.max() > 2:
        raise ValueError("non-manifold mesh: an edge is shared by more than two triangles")
    edges = np.stack([uniq // n_vertices, uniq % n_vertices], axis=1)
    opposite = np.full((len(uniq), 2), -1, dtype=np.int64)
    order = np.argsort(inverse, kind="stable")
    inv_sorted = inverse[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = inv_sorted[1:] != inv_sorted[:-1]
    opposite[inv_sorted[first], 0] = c[order[first]]
    opposite[inv_sorted[~first], 1] = c[order[~first]]
    return edges, inverse.reshape(-1, 3), opposite


def subdivided_counts(triangles: np.ndarray, n_vertices: int, levels: int) -> list[tuple[int, int]]:
    """(vertices, triangles) of the mesh at levels 0..``levels``, from Euler's recurrence without subdividing."""
    tris = np.asarray(triangles).reshape(-1, 3)
    v, t = int(n_vertices), len(tris)
    e = len(edge_table(tris, n_vertices)[0]) if t else 0
    out = [(v, t)]
    for _ in range(levels):
        v, e, t = v + e, 2 * e + 3 * t, 4 * t
        out.append((v, t))
    return out


def levels_for_vertices(
    target: int,
    triangles: np.ndarray | None = None,
    n_vertices: int | None = None,
    max_levels: int = 8,
) -> int:
    """The subdivision level whose vertex count is closest in ratio to ``target`` (default: the default layout).

    Levels quadruple the triangles, so a count is matched to within a factor of two; for the default face a
    target of 50,000 gives level 5 (29,024 vertices) and 100,000 gives level 6 (115,392).
    """
    if triangles is None:
        triangles, n_vertices = DEFAULT_LAYOUT.triangles, DEFAULT_LAYOUT.n_markers
    if n_vertices is None:
        n_vertices = int(np.max(triangles)) + 1
    counts = subdivided_counts(triangles, n_vertices, max_levels)
    err = [abs(np.log(max(v, 1) / max(target, 1))) for v, _ in counts]
    return int(np.argmin(err))


@dataclass(frozen=True)
class _Rules:
    """How Loop's rules classify a mesh's vertices and edges (shared by a subdivision step and the limit)."""

    edges: np.ndarray
    tri_edges: np.ndarray
    opposite: np.ndarray
    boundary: np.ndarray  # per edge
    valence: np.ndarray
    interior: np.ndarray  # per vertex: Loop's interior mask
    on_boundary: np.ndarray  # per vertex: the B-spline boundary mask
    beta: np.ndarray


def _rules(tris: np.ndarray, n: int, corners: np.ndarray) -> _Rules:
    edges, tri_edges, opp = edge_table(tris, n)
    boundary = opp[:, 1] < 0
    valence = np.bincount(edges.ravel(), minlength=n)
    bnd_count = np.bincount(edges[boundary].ravel(), minlength=n)
    fixed = corners | (bnd_count > 2) | (valence == 0)  # where two boundaries touch, a vertex keeps its place
    on_boundary = (bnd_count > 0) & ~fixed
    interior = (bnd_count == 0) & ~fixed
    with np.errstate(divide="ignore", invalid="ignore"):
        nv = valence.astype(np.float64)
        beta = (5.0 / 8.0 - (3.0 / 8.0 + 0.25 * np.cos(2 * np.pi / nv)) ** 2) / nv
    beta = np.where(interior, beta, 0.0)
    return _Rules(edges, tri_edges, opp, boundary, valence, interior, on_boundary, beta)


def _vertex_mask(r: _Rules, n: int, w_int: np.ndarray, w_bnd: float) -> tuple[list, list, list]:
    """Triplets of a vertex mask: ``1 - n w`` on the vertex and ``w`` on each neighbour inside, ``1 - 2 w_bnd``
    and ``w_bnd`` on the two boundary neighbours on a boundary, the identity at fixed vertices."""
    verts = np.arange(n)
    self_w = np.where(r.interior, 1.0 - r.valence * w_int, np.where(r.on_boundary, 1.0 - 2.0 * w_bnd, 1.0))
    rows, cols, vals = [verts], [verts], [self_w]
    bnd_edges = r.edges[r.boundary]
    for s, t in ((0, 1), (1, 0)):
        keep = r.interior[r.edges[:, s]]
        rows.append(r.edges[keep, s])
        cols.append(r.edges[keep, t])
        vals.append(w_int[r.edges[keep, s]])
        keepb = r.on_boundary[bnd_edges[:, s]]
        rows.append(bnd_edges[keepb, s])
        cols.append(bnd_edges[keepb, t])
        vals.append(np.full(keepb.sum(), w_bnd))
    return rows, cols, vals


def _loop_step(tris: np.ndarray, n: int, corners: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """One level of Loop subdivision: the (n + E, n) matrix and the 4T triangles (winding kept)."""
    r = _rules(tris, n, corners)
    n_e = len(r.edges)
    # even (vertex) vertices: Loop's mask inside, 3/4 + 1/8 + 1/8 on a boundary, fixed at corners
    rows, cols, vals = _vertex_mask(r, n, r.beta, 0.125)
    # odd (edge) vertices: 3/8, 3/8, 1/8, 1/8 inside; the B-spline midpoint 1/2, 1/2 on a boundary edge
    eid = np.arange(n_e) + n
    w_end = np.where(r.boundary, 0.5, 0.375)
    rows += [eid, eid]
    cols += [r.edges[:, 0], r.edges[:, 1]]
    vals += [w_end, w_end]
    inner = ~r.boundary
    rows += [eid[inner], eid[inner]]
    cols += [r.opposite[inner, 0], r.opposite[inner, 1]]
    vals += [np.full(inner.sum(), 0.125), np.full(inner.sum(), 0.125)]
    S = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n + n_e, n))
    S.sum_duplicates()

    m = r.tri_edges + n  # midpoint vertex of side j (corners j, j+1)
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    mab, mbc, mca = m[:, 0], m[:, 1], m[:, 2]
    new = np.stack(
        [
            np.stack([a, mab, mca], 1),
            np.stack([mab, b, mbc], 1),
            np.stack([mca, mbc, c], 1),
            np.stack([mab, mbc, mca], 1),
        ],
        axis=1,
    ).reshape(-1, 3)
    return S, new


def limit_matrix(triangles: np.ndarray, n_vertices: int, corners: Iterable[int] = ()) -> sp.csr_matrix:
    """Loop's limit-position masks as an (n, n) matrix: where each vertex ends up after infinitely many levels.

    Inside ``(1 - n chi) v + chi sum p_j`` with ``chi = 1 / (3 / (8 beta) + n)``; on a boundary the cubic
    B-spline's ``(1/6, 2/3, 1/6)``; corners stay. Applied after :func:`subdivision_matrix` it puts every vertex
    on the smooth limit surface, and its inverse makes that surface pass through the control points.
    """
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    n = int(n_vertices)
    fixed = np.zeros(n, dtype=bool)
    fixed[np.fromiter(corners, dtype=np.int64)] = True
    if not len(tris):
        return sp.identity(n, format="csr")
    r = _rules(tris, n, fixed)
    with np.errstate(divide="ignore", invalid="ignore"):
        chi = np.where(r.interior, 1.0 / (3.0 / (8.0 * r.beta) + r.valence), 0.0)
    rows, cols, vals = _vertex_mask(r, n, chi, 1.0 / 6.0)
    L = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))
    L.sum_duplicates()
    return L


def subdivision_matrix(
    triangles: np.ndarray,
    n_vertices: int,
    levels: int,
    corners: Iterable[int] = (),
) -> tuple[sp.csr_matrix, np.ndarray]:
    """Loop subdivision as one linear operator: ``S`` (V_sub, n_vertices) CSR and the (T_sub, 3) triangles.

    Interior vertices use Loop's masks (Loop 1987, with his beta), boundary vertices and edges the cubic B-spline
    rules (3/4, 1/8, 1/8 and 1/2, 1/2), so holes and outlines stay smooth curves of their own markers; vertices
    listed in ``corners`` (and any where two boundaries meet) stay fixed. The first ``n_vertices`` rows are the
    original vertices, and every triangle keeps its parent's winding. Rows sum to one (affine invariance).
    """
    if levels < 0:
        raise ValueError(f"levels must be >= 0, got {levels}")
    tris = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    n = int(n_vertices)
    if tris.size and (tris.min() < 0 or tris.max() >= n):
        raise ValueError("triangle index out of range")
    fixed = np.zeros(n, dtype=bool)
    idx = np.fromiter(corners, dtype=np.int64)
    fixed[idx] = True
    S = sp.identity(n, format="csr", dtype=np.float64)
    for _ in range(levels):
        if not len(tris):
            break
        step, tris = _loop_step(tris, S.shape[0], fixed)
        S = (step @ S).tocsr()
        fixed = np.concatenate([fixed, np.zeros(step.shape[0] - len(fixed), dtype=bool)])
    S.eliminate_zeros()
    return S, tris.astype(np.int64)


# ---------------------------------------------------------------------------------------------------- geometry
def tangent_operators(vertices: np.ndarray, triangles: np.ndarray) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """Linear operators ``(G_u, G_v)`` (V, V): the tangents ``G_u P`` and ``G_v P`` of any deformed mesh P.

    Each vertex's tangents are the least-squares gradient of position over its one-ring in a frame fitted to
    ``vertices`` (the rest face): ``[t_u t_v] = sum_j (p_j - p) q_j^T (sum_j q_j q_j^T)^-1`` with ``q_j`` the
    neighbour's rest offset in the tangent plane. The frame is right-handed about the rest normal, so
    ``t_u x t_v`` points the way the triangles wind; the estimate is exact for any affine motion of a one-ring.
    """
    v = np.asarray(vertices, dtype=np.float64)
    n = len(v)
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if not len(t):
        z = sp.csr_matrix((n, n))
        return z, z.copy()
    pairs = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    # no manifold check: a scanned or modelled head may have odd edges (unique on one int64 key: 10x faster)
    keys = np.unique(pairs[:, 0] * np.int64(n) + pairs[:, 1])
    edges = np.stack([keys // n, keys % n], axis=1)
    normals = vertex_normals(v, t)
    # a tangent frame per vertex: e1 from the axis least aligned with the normal, e2 = n x e1
    axis = np.eye(3)[np.argmin(np.abs(normals), axis=1)]
    e1 = np.cross(axis, normals)
    e1 /= np.maximum(np.linalg.norm(e1, axis=1, keepdims=True), 1e-300)
    e2 = np.cross(normals, e1)
    src = np.concatenate([edges[:, 0], edges[:, 1]])
    dst = np.concatenate([edges[:, 1], edges[:, 0]])
    d = v[dst] - v[src]
    q = np.stack([np.sum(d * e1[src], 1), np.sum(d * e2[src], 1)], axis=1)
    # per-vertex 2x2 normal matrix A = sum q q^T, regularised a touch for near-degenerate rings
    A = np.zeros((n, 2, 2))
    np.add.at(A, src, q[:, :, None] * q[:, None, :])
    scale = np.trace(A, axis1=1, axis2=2)
    A += (1e-9 * np.maximum(scale, 1e-300))[:, None, None] * np.eye(2)
    used = scale > 0
    A[~used] = np.eye(2)
    Ainv = np.linalg.inv(A)
    w = np.einsum("ij,ijk->ik", q, Ainv[src])  # (2E, 2): weight of neighbour dst in t_u, t_v of src
    ops = []
    for j in range(2):
        wj = w[:, j]
        rows = np.concatenate([src, src])
        cols = np.concatenate([dst, src])
        vals = np.concatenate([wj, -wj])
        G = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
        G.sum_duplicates()
        ops.append(G)
    return ops[0], ops[1]


def cached_tangent_operators(vertices: np.ndarray, triangles: np.ndarray) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """:func:`tangent_operators`, kept on disk by the mesh's bytes (:mod:`puppet.diskcache`): a head's take
    about a tenth of a second to build and the studio opens on the same heads every time."""
    v = np.ascontiguousarray(vertices, dtype=np.float64)
    t = np.ascontiguousarray(triangles, dtype=np.int64).reshape(-1, 3)

    def build() -> dict[str, np.ndarray]:
        out = {}
        for name, G in zip(("u", "v"), tangent_operators(v, t), strict=True):
            out.update({f"{name}_data": G.data, f"{name}_indices": G.indices, f"{name}_indptr": G.indptr})
        return out

    got = cached_arrays("tangents", [v, t], ("puppet/render/mesh.py", "puppet/face/meshbind.py"), build)
    n = len(v)
    return tuple(
        sp.csr_matrix((got[f"{name}_data"], got[f"{name}_indices"], got[f"{name}_indptr"]), shape=(n, n))
        for name in ("u", "v")
    )


# ---------------------------------------------------------------------------------------------------- the face
def resolve_layout(model: FaceModel, layout: FaceLayout | None = None) -> FaceLayout:
    """The layout to draw a model with: the one given, else the model's own (metadata "layout"), else the
    default 39-marker layout."""
    if layout is not None:
        return layout
    data = model.metadata.get("layout") if model.metadata else None
    if data:
        return layout_from_json(data)
    return DEFAULT_LAYOUT


def _model_marker_map(model: FaceModel, layout: FaceLayout) -> np.ndarray:
    """For each layout marker, its index among the model's markers (-1 when the model lacks it); a model with
    no marker names of the layout but as many markers is taken to be in the layout's order."""
    where = {name: i for i, name in enumerate(model.names)}
    out = np.array([where.get(name, -1) for name in layout.names], dtype=np.int64)
    if np.all(out < 0) and model.dim // 3 == layout.n_markers:
        out = np.arange(layout.n_markers)
    return out


def _rig_of(model: FaceModel) -> RigData | None:
    """The shipped rig a mesh face is drawn over (``metadata["rig"]["name"]``, its parts from the metadata when
    given), or None when the face names none or has another vertex count than that rig."""
    meta = model.metadata.get("rig")
    if not isinstance(meta, Mapping):
        return None
    rig = load_rig(str(meta.get("name") or "ict_head"))
    if rig.n_vertices != model.dim // 3:
        return None
    parts = meta.get("parts")
    if isinstance(parts, Mapping) and parts:
        rig = replace(rig, parts={str(k): (int(v[0]), int(v[1])) for k, v in parts.items()})
    return rig


@dataclass(eq=False)
class FaceMesh:
    """A face model ready to draw: markers in the model's order, its wireframe, and the subdivided surface.

    ``mean`` (M, 3) and ``basis`` (k, M, 3, rows ``s_i e_i``) are the model's, ``S`` (V_sub, M) maps any marker
    field to the surface, ``triangles`` (T_sub, 3) are the surface, ``links`` (L, 2) the wireframe (model
    indices), and ``G_u``/``G_v`` (V_sub, V_sub) give the surface tangents. With ``interpolate`` (the default)
    ``S`` is ``L_fine @ S_loop @ inv(L_0)``: the Loop limit surface through the markers themselves, so the skin
    passes through every marker and the outline and the mouth keep their captured size; without it ``S`` is
    plain Loop subdivision ``S_loop``, which shrinks towards the markers' B-spline. Markers the layout does not
    name get no surface. A rig face (``metadata["rig"]``, :mod:`puppet.render.rig`) keeps its rig in ``rig``
    (triangles, parts, landmarks) and its ``units``.
    """

    names: list[str]
    layout: FaceLayout
    levels: int
    mean: np.ndarray
    basis: np.ndarray
    S: sp.csr_matrix
    triangles: np.ndarray
    links: np.ndarray
    control_triangles: np.ndarray
    G_u: sp.csr_matrix
    G_v: sp.csr_matrix
    corners: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    S_loop: sp.csr_matrix | None = None
    interpolate: bool = True
    where: dict[str, int] = field(default_factory=dict)
    marker_vertices: np.ndarray | None = None
    display: tuple[float, np.ndarray, np.ndarray] | None = None
    rig: RigData | None = None
    units: str = "mm"
    shading_triangles: np.ndarray | None = None
    """The triangles the surface's normals come from when they are not ``triangles``: a rig face drawn at a level
    of detail (:mod:`puppet.render.lod`) keeps the full mesh's normals on its fewer triangles."""
    frame_box: tuple[np.ndarray, np.ndarray] | None = None
    """The (lo, hi) box a camera frames a mesh face by, when its file says (``metadata["mesh"]["frame_box"]``: a
    character's head, not its whole body); None frames every vertex."""

    @property
    def is_mesh_face(self) -> bool:
        """Whether this is a bound mesh's own surface (:func:`puppet.meshbind.mesh_model`), not the markers'."""
        return self.marker_vertices is not None

    @classmethod
    def _from_mesh_face(cls, model: FaceModel, lod: bool = False, cache: bool = False) -> FaceMesh:
        """The surface of a mesh face: its own vertices and triangles (``S`` the identity), the bound vertices as
        its markers, shown in the marker frame and units when the face file carries the alignment. With ``lod``
        a rig face draws its rig's level of detail (:func:`puppet.render.rig.lod_triangles`)."""
        info = model.metadata.get("mesh") or {}
        m = model.dim // 3
        rig = _rig_of(model)
        faces_in = info.get("faces")  # a rig face may leave its triangles out: they are the rig's
        if faces_in is None:
            faces_in = rig.triangles if rig is not None else np.zeros((0, 3))
        faces = np.asarray(faces_in, dtype=np.int64).reshape(-1, 3)
        faces = faces[np.all((faces >= 0) & (faces < m), axis=1)]
        marker_names = list(info.get("markers") or [])
        bound_in = info.get("bound") or []
        rig_markers = (model.metadata.get("rig") or {}).get("markers") if rig is not None else None
        if not len(bound_in) and isinstance(rig_markers, Mapping):  # a rig's own markers: name -> vertex
            marker_names, bound_in = list(rig_markers), [int(v) for v in rig_markers.values()]
        elif not len(bound_in) and rig_markers:
            bound_in = [int(v) for v in rig_markers]
        bound = np.asarray(bound_in, dtype=np.int64).reshape(-1)
        bound = bound[(bound >= 0) & (bound < m)]
        links: list[tuple[int, int]] = []
        if len(marker_names) == len(bound):
            at = {n: i for i, n in enumerate(marker_names)}
            names = DEFAULT_LAYOUT.names
            pairs = [(names[a], names[b]) for a, b in DEFAULT_LAYOUT.links]
            links = [(at[a], at[b]) for a, b in pairs if a in at and b in at]
        display = None
        align = info.get("to_markers")
        if isinstance(align, dict):
            display = (
                float(align["scale"]),
                np.asarray(align["rotation"], dtype=np.float64).reshape(3, 3),
                np.asarray(align["shift"], dtype=np.float64).reshape(3),
            )
        empty = FaceLayout((), np.zeros((0, 3)), (), (), (), (), np.zeros((0, 3), dtype=np.int64))
        mesh = cls(
            names=list(model.names),
            layout=empty,
            levels=0,
            mean=np.zeros((m, 3)),
            basis=np.zeros((0, m, 3)),
            S=sp.identity(m, format="csr", dtype=np.float64),
            triangles=faces,
            links=np.asarray(links, dtype=np.int64).reshape(-1, 2),
            control_triangles=faces,
            G_u=sp.csr_matrix((0, 0)),
            G_v=sp.csr_matrix((0, 0)),
            interpolate=False,
            marker_vertices=bound,
            display=display,
            rig=rig,
            units=str((model.metadata.get("rig") or {}).get("units", "cm")) if rig is not None else "mm",
        )
        mesh.S_loop = mesh.S
        box = info.get("frame_box")
        if box is not None and np.shape(box) == (2, 3):
            mesh.frame_box = (np.asarray(box[0], dtype=np.float64), np.asarray(box[1], dtype=np.float64))
        if lod and rig is not None and faces_in is rig.triangles and rig.lod is not None:
            mesh.shading_triangles, mesh.triangles = faces, np.asarray(rig.lod, dtype=np.int64)
        mesh.set_model(model, cache=cache)
        return mesh

    @classmethod
    def from_model(
        cls,
        model: FaceModel,
        layout: FaceLayout | None = None,
        levels: int = 3,
        corners: Iterable[str] | None = None,
        interpolate: bool = True,
        lod: bool = False,
        cache: bool = False,
    ) -> FaceMesh:
        """Build the mesh of a model, matching the layout's markers to the model's by name.

        ``corners`` names boundary markers that stay sharp (default: the layout's "mouth_corners" region, so
        the lips meet at a point as they do on a face); ``interpolate`` puts the surface through the markers.
        ``lod`` draws a rig face at its rig's level of detail (fewer triangles, the same vertices and normals);
        ``cache`` keeps its tangent frames on disk for the next session (a face one opens on, not each edit).
        """
        if (model.metadata or {}).get("kind") == "mesh":
            return cls._from_mesh_face(model, lod=lod, cache=cache)
        layout = resolve_layout(model, layout)
        m = model.dim // 3
        to_model = _model_marker_map(model, layout)
        tris = to_model[np.asarray(layout.triangles, dtype=np.int64).reshape(-1, 3)]
        tris = tris[np.all(tris >= 0, axis=1)]
        links = [(to_model[a], to_model[b]) for a, b in layout.links]
        links = [(a, b) for a, b in links if a >= 0 and b >= 0]
        if not links and model.metadata.get("links"):
            where = {name: i for i, name in enumerate(model.names)}
            links = [(where[a], where[b]) for a, b in model.metadata["links"] if a in where and b in where]
        # marker index by layout name (the regions speak the layout's names) or by the model's own name
        where = {name: int(i) for name, i in zip(layout.names, to_model, strict=True) if i >= 0}
        where.update({name: i for i, name in enumerate(model.names)})
        if corners is None:
            corners = layout.regions.get("mouth_corners", ())
        corner_idx = np.array(sorted(where[c] for c in corners if c in where), dtype=np.int64)
        mesh = cls(
            names=list(model.names),
            layout=layout,
            levels=int(levels),
            mean=np.zeros((m, 3)),
            basis=np.zeros((0, m, 3)),
            S=sp.csr_matrix((0, m)),
            triangles=np.zeros((0, 3), dtype=np.int64),
            links=np.asarray(links, dtype=np.int64).reshape(-1, 2),
            control_triangles=tris,
            G_u=sp.csr_matrix((0, 0)),
            G_v=sp.csr_matrix((0, 0)),
            corners=corner_idx,
            interpolate=bool(interpolate),
            where=where,
        )
        S_loop, mesh.triangles = subdivision_matrix(tris, m, levels, corners=corner_idx)
        mesh.S_loop = S_loop
        mesh.S = S_loop
        if interpolate and len(tris):
            L0 = limit_matrix(tris, m, corner_idx).toarray()
            Lf = limit_matrix(mesh.triangles, S_loop.shape[0], corner_idx)
            S = (Lf @ S_loop).toarray() @ np.linalg.inv(L0)
            S[np.abs(S) < 1e-12] = 0.0
            mesh.S = sp.csr_matrix(S)
        mesh.set_model(model, cache=cache)
        return mesh

    def set_model(self, model: FaceModel, cache: bool = False) -> None:
        """Take a new mean and components (an edit of the same markers) and refit the tangent frames (with
        ``cache``, kept on disk for the next session: a face the studio opens on, not each edit)."""
        if list(model.names) != self.names:
            raise ValueError("set_model needs a model with the same markers in the same order; build a new mesh")
        m = len(self.names)
        self.mean = np.asarray(model.mean, dtype=np.float64).reshape(m, 3)
        self.basis = (model.components * model.stddev[:, None]).reshape(model.k, m, 3)
        if self.display is not None:  # a mesh face shown in the marker frame: p -> s R p + t
            scale, rot, shift = self.display
            self.mean = scale * self.mean @ rot.T + shift
            self.basis = scale * self.basis @ rot.T
        shading = self.triangles if self.shading_triangles is None else self.shading_triangles
        rest = self.S @ self.mean
        self.G_u, self.G_v = cached_tangent_operators(rest, shading) if cache else tangent_operators(rest, shading)

    @property
    def k(self) -> int:
        """Number of components."""
        return int(self.basis.shape[0])

    @property
    def n_markers(self) -> int:
        """Number of markers (M)."""
        return len(self.names)

    @property
    def n_vertices(self) -> int:
        """Number of surface vertices after subdivision (V_sub)."""
        return int(self.S.shape[0])

    def _stack(self) -> np.ndarray:
        """(M, 3 (k + 1)): the marker basis, components then the mean, as columns for the sparse operators."""
        rows = np.concatenate([self.basis, self.mean[None]], axis=0)  # (k+1, M, 3)
        return rows.transpose(1, 0, 2).reshape(self.n_markers, -1)

    @property
    def n_wire(self) -> int:
        """Number of points the wireframe draws: the markers, or a mesh face's bound vertices."""
        return self.n_markers if self.marker_vertices is None else len(self.marker_vertices)

    def wire_basis(self) -> np.ndarray:
        """(k + 1, n_wire, 3) float32: the markers' ``s_i e_i`` rows then the mean, as the GPU blends them."""
        rows = np.concatenate([self.basis, self.mean[None]], axis=0)
        if self.marker_vertices is not None:
            rows = rows[:, self.marker_vertices]
        return rows.astype(np.float32)

    def surface_basis(self) -> np.ndarray:
        """(k + 1, V_sub, 3) float32: ``S @ (s_i e_i)`` rows then ``S @ mean``, the subdivided basis."""
        sub = self.S @ self._stack()  # (V_sub, 3(k+1))
        return sub.reshape(self.n_vertices, self.k + 1, 3).transpose(1, 0, 2).astype(np.float32)

    def tangent_basis(self) -> np.ndarray:
        """(2, k + 1, V_sub, 3) float32: the tangent operators applied to the surface basis (u then v)."""
        sub = self.S @ self._stack()
        out = np.empty((2, self.k + 1, self.n_vertices, 3), dtype=np.float32)
        for j, G in enumerate((self.G_u, self.G_v)):
            out[j] = (G @ sub).reshape(self.n_vertices, self.k + 1, 3).transpose(1, 0, 2)
        return out

    def markers(self, coeffs: np.ndarray) -> np.ndarray:
        """(M, 3) marker positions for coefficients ``coeffs`` (k,) in sigma (float64, on the CPU)."""
        c = np.asarray(coeffs, dtype=np.float64)
        return self.mean + np.tensordot(c, self.basis, axes=1)

    def surface(self, coeffs: np.ndarray) -> np.ndarray:
        """(V_sub, 3) subdivided surface for coefficients ``coeffs``: the CPU reference of the GPU blend."""
        return self.S @ self.markers(coeffs)

    def indices(self, names: Iterable[str]) -> np.ndarray:
        """Model indices of the named markers (layout or model names) that this face has, in the order given."""
        return np.array([self.where[n] for n in names if n in self.where], dtype=np.int64)

    def region(self, region: str) -> np.ndarray:
        """Model indices of the markers of one of the layout's regions (empty when the layout has no such)."""
        return self.indices(self.layout.regions.get(region, ()))

    def bounds(self, coeffs: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) corners of the axis-aligned box around the markers (the mean face by default); for a rig face
        the box a camera frames it by, the face from chin to brows (:func:`puppet.render.rig.face_box`), not the
        whole head with its neck; for a mesh face that names one, its ``frame_box``."""
        if coeffs is None and self.frame_box is not None:
            return self.frame_box[0].copy(), self.frame_box[1].copy()
        pts = self.mean if coeffs is None else self.markers(coeffs)
        if self.rig is not None:
            return face_box(pts, self.rig.landmarks, self.units)
        return pts.min(axis=0), pts.max(axis=0)
