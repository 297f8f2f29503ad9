"""The fox new face: shipped in data/, a long-muzzled head that opens its mouth from the captured coefficients."""

import numpy as np
import pytest

from puppet.capture.layout import DEFAULT_LAYOUT
from puppet.face.fox import load_fox, make_fox
from puppet.face.model import FaceModel

L = DEFAULT_LAYOUT


@pytest.fixture(scope="module")
def source() -> FaceModel:
    from puppet.capture.formats import read_capture
    from puppet.face.fit import build_model
    from puppet.resources import synthetic_capture_path

    model, _ = build_model(read_capture(synthetic_capture_path()))
    return model


@pytest.fixture(scope="module")
def fox() -> FaceModel:
    return load_fox()


def at(model: FaceModel, c: np.ndarray, name: str) -> np.ndarray:
    return model.markers(c)[model.names.index(name)]


def muzzle(model: FaceModel) -> float:
    """Nose tip z minus the temples' z: how far the face reaches forward of the side of the head."""
    p = model.markers(np.zeros(model.k))
    temples = [model.names.index(n) for n in ("TEMPLE_L", "TEMPLE_R")]
    return float(p[model.names.index("NOSE_TIP"), 2] - p[temples, 2].mean())


def test_fox_loads_from_data(fox):
    assert fox.names == list(L.names)
    assert fox.dim == 39 * 3
    assert fox.metadata["kind"] == "new_face" and fox.metadata["edited"] is True
    derived = fox.metadata["derived_from"]
    assert derived["source"] == "synthetic_capture.trc"
    assert len(derived["model_sha256"]) == 64
    assert derived["names"] == list(L.names)


def test_fox_file_is_up_to_date(fox, source):
    """data/fox.npz is what ``python -m puppet.face.fox`` makes from today's default capture."""
    made = make_fox(source)
    np.testing.assert_allclose(fox.mean, made.mean, atol=1e-6)
    np.testing.assert_allclose(
        fox.components * fox.stddev[:, None], made.components * made.stddev[:, None], atol=1e-6
    )
    np.testing.assert_allclose(fox.stddev, source.stddev, rtol=1e-9)


def test_fox_muzzle_is_much_longer(fox, source):
    assert muzzle(fox) > 1.8 * muzzle(source)
    assert muzzle(fox) > 120.0
    # and the mouth is narrower and further forward
    zero = np.zeros(fox.k)
    width = lambda m: at(m, zero, "MOUTH_CORNER_L")[0] - at(m, zero, "MOUTH_CORNER_R")[0]  # noqa: E731
    assert width(fox) < 0.8 * width(source)
    assert at(fox, zero, "LIP_UPPER_C")[2] > at(source, zero, "LIP_UPPER_C")[2] + 60.0


def test_fox_mouth_opens_as_c1_rises(fox):
    gaps, chins = [], []
    for c1 in np.linspace(-2.0, 3.0, 51):
        c = np.zeros(fox.k)
        c[0] = c1
        gaps.append(np.linalg.norm(at(fox, c, "LIP_LOWER_C") - at(fox, c, "LIP_UPPER_C")))
        chins.append(at(fox, c, "CHIN")[1] - at(fox, c, "LIP_UPPER_C")[1])
    assert np.all(np.diff(gaps) > 0)
    assert np.all(np.diff(chins) < 0)  # the chin drops relative to the upper lip
    c = np.zeros(fox.k)
    c[0] = -2.0
    assert at(fox, c, "LIP_LOWER_C")[1] < at(fox, c, "LIP_UPPER_C")[1]  # closed up, the lips still do not cross
    # the skull stays put while the jaw opens
    c[0] = 3.0
    for name in ("FOREHEAD_C", "TEMPLE_L", "NOSE_BRIDGE", "NOSE_TIP"):
        np.testing.assert_allclose(at(fox, c, name), at(fox, np.zeros(fox.k), name), atol=0.2)


def test_fox_lateral_jaw_moves_its_jaw_sideways(fox):
    c = np.zeros(fox.k)
    c[1] = 1.0
    zero = np.zeros(fox.k)
    for name in ("CHIN", "LIP_LOWER_C", "JAW_L", "JAW_R"):
        assert at(fox, c, name)[0] - at(fox, zero, name)[0] > 1.0
    assert abs(at(fox, c, "NOSE_TIP")[0] - at(fox, zero, "NOSE_TIP")[0]) < 0.1


def test_fox_is_left_right_symmetric(fox):
    mean = fox.mean.reshape(-1, 3)
    np.testing.assert_allclose(L.mirror(mean), mean, atol=1e-9)
    assert np.all(mean[list(L.midline), 0] == 0.0)
    disp = (fox.components * fox.stddev[:, None]).reshape(fox.k, -1, 3)
    signs = fox.metadata["component_symmetry"]
    assert signs[0] == 1 and signs[1] == -1
    for d, s in zip(disp, signs, strict=True):
        np.testing.assert_allclose(L.mirror(d), s * d, atol=1e-9)
    c = np.zeros(fox.k)
    c[0] = 2.0
    face = fox.markers(c)
    np.testing.assert_allclose(L.mirror(face), face, atol=1e-9)  # opening the mouth keeps it symmetric


def test_make_fox_needs_the_default_layout():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="default 39-marker layout"):
        make_fox(FaceModel.fit(rng.standard_normal((40, 12)), k=3))


def test_plot_fox(fox, source, tmp_path):
    pytest.importorskip("matplotlib")
    from puppet.face.fox import plot_fox

    out = plot_fox(fox, tmp_path / "fox.png", source)
    assert out.stat().st_size > 10_000
