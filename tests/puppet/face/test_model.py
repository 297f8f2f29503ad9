"""The face model: fitting against an independent reference, reconstruction, projection, clamp and files."""

import json

import numpy as np
import pytest
from scipy.linalg import subspace_angles

from puppet.face.model import FORMAT_VERSION, FaceModel, ModelError, pick_solver


def low_rank(n: int, d: int, rank: int = 12, noise: float = 0.01, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    basis, _ = np.linalg.qr(rng.standard_normal((d, rank)))
    scores = rng.standard_normal((n, rank)) * np.geomspace(20, 0.5, rank)
    return 5 + scores @ basis.T + noise * rng.standard_normal((n, d))


@pytest.mark.parametrize("solver", ["covariance", "gram", "svd", "randomized"])
@pytest.mark.parametrize("shape", [(300, 117), (60, 900)])
def test_solvers_agree_with_scikit_learn(solver, shape):
    sklearn = pytest.importorskip("sklearn.decomposition")
    X = low_rank(*shape)
    k = 8
    ours = FaceModel.fit(X, k=k, solver=solver)
    ref = sklearn.PCA(n_components=k, svd_solver="full").fit(X)
    assert np.degrees(subspace_angles(ours.components.T, ref.components_.T)).max() < 1e-3
    np.testing.assert_allclose(ours.stddev**2, ref.explained_variance_, rtol=1e-6)
    np.testing.assert_allclose(ours.explained_variance_ratio, ref.explained_variance_ratio_, rtol=1e-6)
    np.testing.assert_allclose(ours.mean, ref.mean_, atol=1e-10)
    # each component equal up to sign, not just the subspace
    dots = np.abs(np.sum(ours.components * ref.components_, axis=1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-6)


def test_components_are_orthonormal():
    m = FaceModel.fit(low_rank(500, 117), k=20)
    np.testing.assert_allclose(m.components @ m.components.T, np.eye(20), atol=1e-12)
    assert np.all(np.diff(m.stddev) <= 0)


def test_exact_reconstruction_with_all_components():
    rng = np.random.default_rng(3)
    X = rng.standard_normal((200, 30)) @ rng.standard_normal((30, 30))
    m = FaceModel.fit(X, k=30)
    c = m.project(X)
    np.testing.assert_allclose(m.reconstruct(c, dtype=np.float64), X, atol=1e-9)
    np.testing.assert_allclose(m.reconstruct(c[7], dtype=np.float64), X[7], atol=1e-9)


def test_coefficients_are_in_sigma():
    m = FaceModel.fit(low_rank(2000, 60), k=5)
    c = m.project(low_rank(2000, 60))
    np.testing.assert_allclose(c.std(axis=0, ddof=1), 1.0, rtol=1e-9)
    np.testing.assert_allclose(c.mean(axis=0), 0.0, atol=1e-9)


def test_variance_fraction_picks_fewest_components():
    m = FaceModel.fit(low_rank(400, 117), variance=0.99)
    cum = np.cumsum(m.explained_variance_ratio)
    assert cum[-1] >= 0.99
    assert m.k == 1 or cum[-2] < 0.99


def test_float32_reconstruction_into_preallocated_output():
    m = FaceModel.fit(low_rank(300, 117), k=10)
    c = np.linspace(-2, 2, 10).astype(np.float32)
    out = np.empty(117, dtype=np.float32)
    res = m.reconstruct(c, out=out)
    assert res is out
    np.testing.assert_allclose(out, m.reconstruct(c, dtype=np.float64), atol=1e-4)
    batch = np.stack([c, -c, 0 * c])
    outb = np.empty((3, 117), dtype=np.float32)
    m.reconstruct(batch, out=outb)
    np.testing.assert_allclose(outb[1], m.reconstruct(-c), atol=1e-5)
    np.testing.assert_allclose(outb[2], m.mean, atol=1e-4)


def test_clamp_keeps_every_coefficient_inside_limits():
    m = FaceModel.fit(low_rank(300, 117), k=10)
    m.set_limits(np.linspace(1, 3, 10))
    rng = np.random.default_rng(1)
    c = rng.standard_normal((5000, 10)) * 4
    out = m.clamp(c)
    assert np.all(np.abs(out) <= m.limits + 1e-12)
    assert np.all(np.linalg.norm(out, axis=1) <= m.max_norm + 1e-9)
    assert m.in_valid_space(out).all()
    # inside the space, clamp changes nothing
    inside = c[m.in_valid_space(c)]
    assert len(inside) > 0
    np.testing.assert_array_equal(m.clamp(inside), inside)
    # single vector
    one = m.clamp(np.full(10, 10.0))
    assert np.linalg.norm(one) <= m.max_norm + 1e-9


def test_save_load_round_trip(tmp_path):
    m = FaceModel.fit(low_rank(300, 117), k=7, metadata={"names": [f"P{i}" for i in range(39)], "rate": 15.0})
    m.set_limits(2.5, 4.0)
    path = tmp_path / "face.npz"
    m.save(path)
    back = FaceModel.load(path)
    for key in ("mean", "components", "stddev", "explained_variance_ratio", "limits"):
        np.testing.assert_array_equal(getattr(back, key), getattr(m, key))
    assert back.max_norm == 4.0
    assert back.names[0] == "P0"
    assert back.metadata["format_version"] == FORMAT_VERSION
    with np.load(path, allow_pickle=False) as raw:
        meta = json.loads(str(raw["metadata"]))
        assert raw["components"].shape == (7, 117)
    assert meta["rate"] == 15.0


def test_newer_format_version_is_refused(tmp_path):
    m = FaceModel.fit(low_rank(50, 12, rank=5), k=3)
    path = tmp_path / "new.npz"
    m.save(path)
    with np.load(path) as raw:
        arrays = dict(raw)
    arrays["format_version"] = np.array(FORMAT_VERSION + 1)
    np.savez(path, **arrays)
    with pytest.raises(ModelError, match="upgrade facepuppet"):
        FaceModel.load(path)


def test_load_errors_name_the_file(tmp_path):
    bad = tmp_path / "junk.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ModelError, match="junk.npz"):
        FaceModel.load(bad)
    with pytest.raises(ModelError, match="missing.npz"):
        FaceModel.load(tmp_path / "missing.npz")
    np.savez(tmp_path / "partial.npz", mean=np.zeros(3))
    with pytest.raises(ModelError, match="missing components"):
        FaceModel.load(tmp_path / "partial.npz")


def test_fit_refuses_nan_and_bad_k():
    X = low_rank(20, 9, rank=5)
    with pytest.raises(ModelError, match="out of range"):
        FaceModel.fit(X, k=50)
    X[3, 2] = np.nan
    with pytest.raises(ModelError, match="fill gaps"):
        FaceModel.fit(X)


def test_solver_choice_by_shape():
    assert pick_solver(2000, 117, 20) == "covariance"
    assert pick_solver(300, 117, 20) == "covariance"
    assert pick_solver(2000, 30000, 20) == "randomized"
    assert pick_solver(200, 30000, None) == "gram"
