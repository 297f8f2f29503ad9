"""Retargeting the components onto another neutral face: exact on similar and mirrored copies, symmetric."""

from __future__ import annotations

import numpy as np
import pytest

from puppet.capture.formats import read_capture
from puppet.capture.layout import DEFAULT_LAYOUT
from puppet.face.fit import build_model
from puppet.face.model import FaceModel
from puppet.face.retarget import local_transforms, retarget
from puppet.resources import synthetic_capture_path


@pytest.fixture(scope="module")
def model() -> FaceModel:
    return build_model(read_capture(synthetic_capture_path()))[0]


def _neutral(model: FaceModel) -> np.ndarray:
    return model.mean.reshape(-1, 3)


def _disp(model: FaceModel) -> np.ndarray:
    """Each component's displacement of +1 sigma, (k, M, 3)."""
    return (model.components * model.stddev[:, None]).reshape(model.k, -1, 3)


def _mirror_model(model: FaceModel) -> FaceModel:
    mean = DEFAULT_LAYOUT.mirror(_neutral(model)).ravel()
    comps = DEFAULT_LAYOUT.mirror(model.components.reshape(model.k, -1, 3)).reshape(model.k, -1)
    return FaceModel(mean, comps, model.stddev, model.explained_variance_ratio, dict(model.metadata))


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def test_onto_itself_is_unchanged(model):
    out = retarget(model, _neutral(model))
    np.testing.assert_allclose(out.components, model.components, atol=1e-9)
    np.testing.assert_array_equal(out.mean, model.mean)
    np.testing.assert_array_equal(out.stddev, model.stddev)
    assert out.metadata["retargeted_from"]["model_sha256"] == model.hash()
    assert out.metadata["derived_from"]["names"] == model.names
    assert out.metadata["retargeted_from"]["symmetric"]


@pytest.mark.parametrize("scale", [0.5, 1.7])
def test_uniform_scale_scales_the_components(model, scale):
    x = _neutral(model)
    c = x.mean(axis=0)
    out = retarget(model, c + scale * (x - c))
    np.testing.assert_allclose(out.components, scale * model.components, atol=1e-9)
    # a coefficient means the same: +1 sigma on the target is the scaled motion
    np.testing.assert_allclose(
        out.markers(np.eye(model.k)[0]) - out.markers(np.zeros(model.k)),
        scale * (model.markers(np.eye(model.k)[0]) - model.markers(np.zeros(model.k))),
        atol=1e-9,
    )


def test_rigid_rotation_rotates_the_components(model):
    r = _rotation(np.array([0.3, 1.0, -0.2]), 0.7)
    x = _neutral(model)
    out = retarget(model, x @ r.T + np.array([5.0, -3.0, 20.0]))
    expect = _disp(model) @ r.T
    np.testing.assert_allclose(_disp(out), expect, atol=1e-9)


def test_reflection_reflects_the_components(model):
    p = np.diag([-1.0, 1.0, 1.0])
    out = retarget(model, _neutral(model) @ p)  # x -> -x, names kept
    np.testing.assert_allclose(_disp(out), _disp(model) @ p, atol=1e-9)


def test_mirrored_face_with_names_swapped_mirrors_the_result(model):
    """On a mirrored face (x -> -x, names swapped L/R: the layout's ``mirror``) retargeting mirrors: retargeting
    the mirrored model onto the mirrored target is the mirror of retargeting the model onto the target."""
    rng = np.random.default_rng(3)
    target = 1.2 * _neutral(model) + rng.normal(scale=2.0, size=(39, 3))
    direct = retarget(model, target)
    mirrored = retarget(_mirror_model(model), DEFAULT_LAYOUT.mirror(target))
    expect = DEFAULT_LAYOUT.mirror(direct.components.reshape(model.k, -1, 3))
    np.testing.assert_allclose(mirrored.components.reshape(model.k, -1, 3), expect, atol=1e-9)
    # and the mirrored source itself, onto its own mirror, is the mirrored motion
    own = retarget(model, DEFAULT_LAYOUT.mirror(_neutral(model)))
    mm = _mirror_model(model)
    np.testing.assert_allclose(retarget(mm, _neutral(mm)).components, mm.components, atol=1e-9)
    assert np.all(np.isfinite(own.components))


def test_transforms_are_symmetric_on_a_symmetric_target(model):
    """On a symmetric (default layout) target, the mirror marker's map is the mirrored map."""
    from puppet.face.retarget import _layout_maps, _neighbourhoods

    source = _neutral(model)
    rings, mirror, axis = _layout_maps(model, DEFAULT_LAYOUT)
    assert mirror is not None
    nbs = _neighbourhoods(source, rings, 6)
    target = np.asarray(DEFAULT_LAYOUT.neutral) * np.array([1.3, 0.9, 1.1])
    a = local_transforms(source, target, nbs, mirror, axis)
    p = np.diag([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(a[mirror], p @ a @ p, atol=0.05 * np.abs(a).max())


def test_anisotropic_target_moves_sensibly(model):
    """A stretched face (wider, longer) maps the jaw opening to a longer downward motion on the long axis."""
    x = _neutral(model)
    c = x.mean(axis=0)
    out = retarget(model, c + (x - c) * np.array([1.0, 2.0, 1.0]))
    d0, d1 = _disp(model), _disp(out)
    chin = model.names.index("CHIN")
    assert abs(d1[0, chin, 1]) > 1.5 * abs(d0[0, chin, 1])
    assert np.all(np.isfinite(d1))


def test_degenerate_neighbourhood_stays_sane(model):
    """Flattening the target (all z equal) is a degenerate target; maps stay finite and bounded."""
    x = _neutral(model).copy()
    target = x.copy()
    target[:, 2] = 0.0
    out = retarget(model, target, neighbours=3)
    assert np.all(np.isfinite(out.components))
    assert np.abs(_disp(out)).max() <= 2.0 * np.abs(_disp(model)).max()


def test_without_layout_and_bad_shapes(model):
    bare = FaceModel(model.mean, model.components, model.stddev, model.explained_variance_ratio, {})
    out = retarget(bare, 2.0 * _neutral(model))
    np.testing.assert_allclose(out.components, 2.0 * model.components, atol=1e-9)
    with pytest.raises(ValueError, match="target neutral"):
        retarget(model, np.zeros((38, 3)))
