"""The paper's PCA on a rig's geometry, fitted in rig space: the same model as the dense fit, held as rig
weights too."""

from __future__ import annotations

import numpy as np
import pytest

from puppet.face.fit import describe_rig, fit_rig_space, rig_scores
from puppet.face.model import FaceModel, ModelError
from puppet.resources import data_path


@pytest.fixture(scope="module")
def head():
    d = np.load(data_path("ict_head.npz"))
    return d["neutral"], d["deltas"], [str(n) for n in d["names"]]


@pytest.fixture(scope="module")
def performance(head):
    """Sparse random rig weights in [0, 1], a jaw that moves most, as in speech."""
    _, _, names = head
    rng = np.random.default_rng(0)
    n = 400
    W = np.clip(rng.normal(0.15, 0.15, (n, len(names))) * (rng.random(len(names)) < 0.4), 0, 1)
    W[:, names.index("jawOpen")] = 0.5 + 0.45 * np.sin(np.arange(n) / 3.0)
    return W


def test_the_rig_space_fit_is_the_dense_fit(head, performance):
    neutral, deltas, names = head
    W = performance
    model = fit_rig_space(W, deltas, neutral, k=8, metadata={"rig": {"shapes": names}})
    moving = np.abs(deltas).max(axis=(0, 2)) > 1e-6
    X = (neutral[None] + np.einsum("nr,rvj->nvj", W, deltas))[:, moving].reshape(len(W), -1)
    dense = FaceModel.fit(X, k=8, solver="gram")
    E = model.components.reshape(8, -1, 3)[:, moving].reshape(8, -1)
    np.testing.assert_allclose(E @ E.T, np.eye(8), atol=1e-8)
    assert np.linalg.svd(E @ dense.components.T, compute_uv=False).min() > 1 - 1e-8  # the same subspace
    np.testing.assert_allclose(model.stddev, dense.stddev, rtol=1e-8)
    np.testing.assert_allclose(model.explained_variance_ratio, dense.explained_variance_ratio, rtol=1e-6)
    np.testing.assert_allclose(np.abs(rig_scores(model, W, deltas)), np.abs(dense.project(X)), atol=1e-6)
    # the mean and every component are exactly geometry of the rig: rig weights reproduce the face
    c = rig_scores(model, W[7:8], deltas)[0]
    face = model.reconstruct(c, dtype=np.float64).reshape(-1, 3)
    w = model.rig_weights(c, clip=False)
    np.testing.assert_allclose(face, neutral + np.einsum("r,rvj->vj", w, deltas), atol=1e-9)
    full = fit_rig_space(W, deltas, neutral, variance=1.0)  # every component: the frame itself comes back
    c = rig_scores(full, W[7:8], deltas)[0]
    np.testing.assert_allclose(full.rig_weights(c, clip=False), W[7], atol=1e-6)


def test_pc1_of_a_jaw_driven_performance_opens_the_jaw_in_rig_terms_and_in_words(head, performance):
    neutral, deltas, names = head
    model = fit_rig_space(performance, deltas, neutral, k=5, metadata={"rig": {"shapes": names}})
    first = describe_rig(model, 1)[0]
    assert first.top_shapes[0][0] == "jawOpen" and first.top_shapes[0][1] > 0
    assert "opens the jaw" in first.reading
    assert model.rig_weights(np.full(model.k, 3.0)).max() <= 1.0  # clipped to what a character takes


def test_rig_arrays_survive_save_and_load(head, performance, tmp_path):
    neutral, deltas, names = head
    model = fit_rig_space(performance[:50], deltas, neutral, k=3, metadata={"rig": {"shapes": names}})
    model.save(tmp_path / "rig.npz")
    back = FaceModel.load(tmp_path / "rig.npz")
    assert back.has_rig and back.rig_names == names
    np.testing.assert_array_equal(back.rig_components, model.rig_components)
    np.testing.assert_array_equal(back.rig_mean, model.rig_mean)


def test_a_performance_where_nothing_moves_is_an_error(head):
    neutral, deltas, _ = head
    with pytest.raises(ModelError, match="nothing moves"):
        fit_rig_space(np.full((10, deltas.shape[0]), 0.3), deltas, neutral)
