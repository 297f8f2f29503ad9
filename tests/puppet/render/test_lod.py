"""The rig's level of detail: a third of the triangles over the rig's own vertices, its borders where they were,
no folds, close to the full surface; the shipped file is what ``python -m puppet.render.lod`` makes."""

from __future__ import annotations

import numpy as np
import pytest

from puppet.face.meshbind import vertex_normals
from puppet.face.rig import LOD_SUFFIX, RigError, load_rig, read_lod
from puppet.render.lod import decimate, surface_error
from puppet.render.mesh import FaceMesh
from puppet.resources import data_path
from tests.puppet.render.test_render_rig import rig_face


def _border_edges(tris: np.ndarray) -> set[tuple[int, int]]:
    e = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    return {tuple(x) for x in uniq[count == 1]}


@pytest.fixture(scope="module")
def rig():
    return load_rig()


def test_the_shipped_rig_carries_a_level_of_detail_of_a_third_of_its_triangles(rig):
    lod = np.asarray(rig.lod_triangles)
    assert lod is not None and lod.shape[1] == 3
    assert 0.25 * len(rig.triangles) < len(lod) < 0.45 * len(rig.triangles)
    assert lod.min() >= 0 and lod.max() < rig.n_vertices
    # no degenerate or repeated triangles
    assert np.all((lod[:, 0] != lod[:, 1]) & (lod[:, 1] != lod[:, 2]) & (lod[:, 0] != lod[:, 2]))
    assert len(np.unique(np.sort(lod, axis=1), axis=0)) == len(lod)


def test_the_level_keeps_the_face_borders_and_folds_nothing(rig):
    lod = np.asarray(rig.lod_triangles, dtype=np.int64)
    a, b = rig.parts["face"]
    full_face = rig.triangles[np.all((rig.triangles >= a) & (rig.triangles <= b), axis=1)]
    lod_face = lod[np.all((lod >= a) & (lod <= b), axis=1)]
    # the lips, the eyelids and the seams: every border vertex of the face is still a border vertex
    full_border = {i for e in _border_edges(np.asarray(full_face)) for i in e}
    lod_border = {i for e in _border_edges(lod_face) for i in e}
    assert full_border <= lod_border
    # no triangle turned against the full mesh's surface (a fold shows as a hole with back faces culled)
    v = np.asarray(rig.neutral, dtype=np.float64)
    normals = vertex_normals(v, rig.triangles)
    fn = np.cross(v[lod_face[:, 1]] - v[lod_face[:, 0]], v[lod_face[:, 2]] - v[lod_face[:, 0]])
    facing = np.einsum("ij,ij->i", fn, normals[lod_face].mean(axis=1))
    assert (facing < 0).mean() < 0.002
    # and the face's shape stays: every full vertex within 2 mm of the level's surface, 0.2 mm on average (cm)
    err = surface_error(v, full_face, lod_face)[np.unique(full_face)]
    assert err.max() < 0.2 and err.mean() < 0.02


def test_the_shipped_level_is_what_the_decimation_makes(rig):
    pytest.importorskip("fast_simplification")
    again = decimate(rig.neutral, rig.triangles, rig.parts)
    assert np.array_equal(
        np.sort(np.sort(again, axis=1), axis=0), np.sort(np.sort(rig.lod_triangles, axis=1), axis=0)
    )


def test_a_rig_face_draws_the_level_with_the_full_meshs_normals():
    face = rig_face()
    full, lod = FaceMesh.from_model(face), FaceMesh.from_model(face, lod=True)
    assert len(lod.triangles) < 0.45 * len(full.triangles) and lod.n_vertices == full.n_vertices
    used = np.unique(lod.triangles)
    tb_full, tb_lod = full.tangent_basis(), lod.tangent_basis()
    # the same tangent frames (so the same normals) at every vertex the level draws
    assert np.allclose(tb_full[:, :, used], tb_lod[:, :, used], atol=1e-5)
    # a face with triangles of its own keeps them
    own = rig_face(faces=full.triangles[:100])
    assert len(FaceMesh.from_model(own, lod=True).triangles) == 100


def test_the_surface_error_is_the_distance_to_the_surface():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.25, 0.25, 0.5], [2, 2, 0]], dtype=np.float64)
    lod = np.array([[0, 1, 2]])
    full = np.array([[0, 1, 3], [1, 2, 4]])
    err = surface_error(v, full, lod)
    assert err[:3] == pytest.approx([0, 0, 0]) and err[3] == pytest.approx(0.5)
    assert err[4] == pytest.approx(np.hypot(1.5, 1.5))  # to the hypotenuse's middle


def test_a_broken_level_of_detail_file_is_one_clear_error(tmp_path):
    bad = tmp_path / f"x{LOD_SUFFIX}"
    bad.write_bytes(b"not a zip")
    with pytest.raises(RigError, match="not a readable level of detail") as info:
        read_lod(bad, 10)
    assert str(bad) in str(info.value)
    out = tmp_path / "y.npz"
    np.savez(out, triangles=np.array([[0, 1, 99]]))
    with pytest.raises(RigError, match="outside the rig's 10"):
        read_lod(out, 10)
    assert read_lod(tmp_path / "missing.npz", 10) is None
    assert data_path(f"ict_head{LOD_SUFFIX}").is_file()
