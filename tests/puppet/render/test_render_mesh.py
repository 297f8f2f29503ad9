"""The subdivided face surface: Loop subdivision as a linear operator, its boundary rules, tangents and bases."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from puppet.capture.layout import DEFAULT_LAYOUT, layout_to_json
from puppet.face.model import FaceModel
from puppet.render.mesh import (
    FaceMesh,
    edge_table,
    levels_for_vertices,
    limit_matrix,
    resolve_layout,
    subdivided_counts,
    subdivision_matrix,
    tangent_operators,
    vertex_normals,
)


def grid(nx: int = 6, ny: int = 5, h: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """A regular triangulated planar grid (all diagonals the same way, counter-clockwise seen from +z)."""
    xs, ys = np.meshgrid(np.arange(nx) * h, np.arange(ny) * h)
    pts = np.c_[xs.ravel(), ys.ravel(), np.zeros(nx * ny)]
    tris = []
    for j in range(ny - 1):
        for i in range(nx - 1):
            a, b, c, d = j * nx + i, j * nx + i + 1, (j + 1) * nx + i + 1, (j + 1) * nx + i
            tris += [(a, b, c), (a, c, d)]
    return pts, np.array(tris)


def signed_areas(pts: np.ndarray, tris: np.ndarray) -> np.ndarray:
    return np.cross(pts[tris[:, 1]] - pts[tris[:, 0]], pts[tris[:, 2]] - pts[tris[:, 0]])[:, 2] / 2


@pytest.mark.parametrize("levels", [1, 2, 4])
def test_rows_sum_to_one_and_weights_are_convex(levels):
    corners = [DEFAULT_LAYOUT.index("MOUTH_CORNER_L")]
    S, tris = subdivision_matrix(DEFAULT_LAYOUT.triangles, DEFAULT_LAYOUT.n_markers, levels, corners)
    assert sp.isspmatrix_csr(S)
    v, t = subdivided_counts(DEFAULT_LAYOUT.triangles, DEFAULT_LAYOUT.n_markers, levels)[-1]
    assert S.shape == (v, DEFAULT_LAYOUT.n_markers) and tris.shape == (t, 3)
    np.testing.assert_allclose(np.asarray(S.sum(axis=1)).ravel(), 1.0, atol=1e-12)
    assert S.min() >= 0.0
    # the original vertices keep their indices, and a corner stays put
    np.testing.assert_allclose(S[corners[0]].toarray().ravel(), np.eye(DEFAULT_LAYOUT.n_markers)[corners[0]])


@pytest.mark.parametrize("levels", [1, 3])
def test_planar_grid_is_reproduced(levels):
    pts, tris = grid()
    corners = [0, 5, 24, 29]  # the rectangle's corners are sharp
    S, sub = subdivision_matrix(tris, len(pts), levels, corners)
    fine = S @ pts
    step = 10.0 / 2**levels
    # linear precision: every subdivided vertex is a node of the grid refined 2^levels times, each node once
    nodes = np.round(fine[:, :2] / step)
    np.testing.assert_allclose(fine[:, :2], nodes * step, atol=1e-9)
    np.testing.assert_allclose(fine[:, 2], 0.0, atol=1e-12)
    assert len({tuple(n) for n in nodes}) == len(nodes) == (5 * 2**levels + 1) * (4 * 2**levels + 1)
    # and the triangles tile it with the parents' winding
    np.testing.assert_allclose(signed_areas(fine, sub), 50.0 / 4**levels, rtol=1e-9)


def test_straight_boundary_and_b_spline_rule():
    pts, tris = grid()
    S, _ = subdivision_matrix(tris, len(pts), 1)
    bottom = 2  # a boundary vertex on a straight side: 3/4 itself, 1/8 each boundary neighbour
    row = S[bottom].toarray().ravel()
    assert row[bottom] == pytest.approx(0.75)
    assert row[1] == pytest.approx(0.125) and row[3] == pytest.approx(0.125)
    assert np.count_nonzero(row) == 3


def test_loop_interior_mask():
    pts, tris = grid()
    S, _ = subdivision_matrix(tris, len(pts), 1)
    inner = 2 * 6 + 2  # valence 6: Loop's beta = 1/16
    row = S[inner].toarray().ravel()
    assert row[inner] == pytest.approx(1 - 6 / 16)
    assert np.count_nonzero(row) == 7 and np.allclose(np.sort(row)[-7:-1], 1 / 16)


def test_subdivided_face_is_a_consistent_mesh():
    levels = 3
    S, tris = subdivision_matrix(DEFAULT_LAYOUT.triangles, DEFAULT_LAYOUT.n_markers, levels)
    edges, _, opposite = edge_table(tris, S.shape[0])
    # each directed edge appears once (consistent winding), each undirected edge once or twice
    directed = np.r_[tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]
    assert len({tuple(e) for e in directed}) == len(directed)
    # Euler characteristic kept (an annulus: the face outline and the mouth), two boundary loops
    assert S.shape[0] - len(edges) + len(tris) == 0
    boundary = edges[opposite[:, 1] < 0]
    assert np.all(np.bincount(boundary.ravel())[np.unique(boundary)] == 2)
    n_loops = _count_loops(boundary)
    assert n_loops == 2
    # every vertex is used and the surface faces the viewer (+z)
    assert len(np.unique(tris)) == S.shape[0]
    normals = vertex_normals(S @ DEFAULT_LAYOUT.neutral, tris)
    assert np.all(normals[:, 2] > 0.0)


def _count_loops(edges: np.ndarray) -> int:
    parent = {int(v): int(v) for v in np.unique(edges)}

    def find(v: int) -> int:
        while parent[v] != v:
            parent[v] = parent[parent[v]]
            v = parent[v]
        return v

    for a, b in edges:
        parent[find(int(a))] = find(int(b))
    return len({find(v) for v in parent})


def test_vertex_counts_and_the_level_for_50k():
    counts = subdivided_counts(DEFAULT_LAYOUT.triangles, DEFAULT_LAYOUT.n_markers, 6)
    assert [v for v, _ in counts] == [39, 134, 492, 1880, 7344, 29024, 115392]
    assert levels_for_vertices(50_000) == 5
    assert levels_for_vertices(100_000) == 6
    assert levels_for_vertices(39) == 0


def test_limit_positions_are_invariant_under_subdivision():
    tris, n = DEFAULT_LAYOUT.triangles, DEFAULT_LAYOUT.n_markers
    S, sub = subdivision_matrix(tris, n, 2)
    fine_limit = (limit_matrix(sub, S.shape[0]) @ S)[:n].toarray()
    np.testing.assert_allclose(fine_limit, limit_matrix(tris, n).toarray(), atol=1e-12)


def test_interpolating_surface_passes_through_the_markers_and_keeps_its_size(model):
    mesh = FaceMesh.from_model(model, levels=3)
    m = mesh.n_markers
    rest = mesh.surface(np.zeros(model.k))
    np.testing.assert_allclose(rest[:m], mesh.mean, atol=1e-9)
    np.testing.assert_allclose(np.asarray(mesh.S.sum(axis=1)).ravel(), 1.0, atol=1e-9)
    # the plain Loop surface shrinks towards the B-spline of the outline, but only by millimetres
    plain = FaceMesh.from_model(model, levels=3, interpolate=False)
    gap = np.linalg.norm(plain.surface(np.zeros(model.k))[:m] - plain.mean, axis=1)
    assert 0.1 < gap.max() < 15.0
    lo, hi = mesh.bounds()
    slo, shi = rest.min(axis=0), rest.max(axis=0)
    assert np.all(slo >= lo - 3.0) and np.all(shi <= hi + 3.0)  # no wild overshoot either


def test_tangent_normals_follow_the_deformed_surface(model):
    mesh = FaceMesh.from_model(model, levels=3)
    rng = np.random.default_rng(1)
    for _ in range(3):
        c = rng.uniform(-2.5, 2.5, model.k)
        pts = mesh.surface(c)
        G_u, G_v = mesh.G_u, mesh.G_v
        n_lin = np.cross(G_u @ pts, G_v @ pts)
        n_lin /= np.linalg.norm(n_lin, axis=1, keepdims=True)
        n_area = vertex_normals(pts, mesh.triangles)
        dots = np.sum(n_lin * n_area, axis=1)
        assert dots.min() > 0.8 and np.median(dots) > 0.999


def test_tangent_operators_are_exact_for_affine_motion():
    pts, tris = grid()
    pts = pts + np.c_[np.zeros((len(pts), 2)), 0.01 * pts[:, 0] ** 1.5]  # a gently curved sheet
    G_u, G_v = tangent_operators(pts, tris)
    A = np.array([[0.9, -0.3, 0.1], [0.35, 0.95, 0.0], [0.0, 0.2, 1.1]])
    moved = pts @ A.T + [5.0, -2.0, 3.0]
    for G in (G_u, G_v):
        np.testing.assert_allclose(G @ moved, (G @ pts) @ A.T, atol=1e-9)
    n = np.cross(G_u @ pts, G_v @ pts)
    assert np.all(n[:, 2] > 0)


def test_bases_are_the_subdivided_model(model):
    mesh = FaceMesh.from_model(model, levels=2)
    sb = mesh.surface_basis()
    assert sb.shape == (model.k + 1, mesh.n_vertices, 3) and sb.dtype == np.float32
    wb = mesh.wire_basis()
    np.testing.assert_allclose(wb.reshape(model.k + 1, -1), model.basis(np.float32), rtol=1e-6, atol=1e-4)
    c = np.linspace(-2, 2, model.k)
    blended = np.tensordot(np.r_[c, 1.0], sb.astype(np.float64), axes=1)
    np.testing.assert_allclose(blended, mesh.surface(c), atol=1e-3)
    np.testing.assert_allclose(mesh.markers(c), model.markers(c), atol=1e-9)
    tb = mesh.tangent_basis()
    assert tb.shape == (2, model.k + 1, mesh.n_vertices, 3)


def test_markers_are_matched_by_name(model):
    perm = np.random.default_rng(0).permutation(model.dim // 3)
    names = [model.names[i] for i in perm]
    cols = (perm[:, None] * 3 + np.arange(3)).ravel()
    shuffled = FaceModel(
        model.mean[cols],
        model.components[:, cols],
        model.stddev,
        model.explained_variance_ratio,
        {**model.metadata, "names": names},
    )
    a = FaceMesh.from_model(model, levels=2)
    b = FaceMesh.from_model(shuffled, levels=2)
    c = np.full(model.k, 0.7)
    sa, sb = a.surface(c), b.surface(c)
    np.testing.assert_allclose(sb[: len(perm)], sa[perm], atol=1e-9)  # the markers, in the model's order
    order = lambda p: p[np.lexsort(np.round(p, 6).T)]  # noqa: E731  the same surface, vertices in any order
    np.testing.assert_allclose(order(sb), order(sa), atol=1e-9)
    np.testing.assert_array_equal(
        np.sort(np.array(names)[b.links], axis=1), np.sort(np.array(a.names)[a.links], axis=1)
    )


def test_layout_comes_from_the_model_metadata(model):
    assert resolve_layout(model).names == DEFAULT_LAYOUT.names
    bare = FaceModel(model.mean, model.components, model.stddev, model.explained_variance_ratio, {})
    assert resolve_layout(bare) is DEFAULT_LAYOUT
    data = layout_to_json()
    data["links"] = data["links"][:3]
    meta = {"names": model.names, "layout": data}
    custom = FaceModel(model.mean, model.components, model.stddev, model.explained_variance_ratio, meta)
    assert len(FaceMesh.from_model(custom, levels=0).links) == 3
