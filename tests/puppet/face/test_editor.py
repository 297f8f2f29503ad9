"""The face editor: mirrored edits of the mean and of components, undo/redo with strokes, exact files."""

import numpy as np
import pytest

from puppet.capture.layout import DEFAULT_LAYOUT, layout_to_json
from puppet.face.editor import FaceEditor
from puppet.face.model import FaceModel

L = DEFAULT_LAYOUT
MIRROR = L.mirror_index()


def field(moves: dict[str, tuple[float, float, float]], antisymmetric: bool = False) -> np.ndarray:
    """An (M, 3) field from left/midline markers, mirrored symmetric ((-dx, dy, dz)) or antisymmetric."""
    d = np.zeros((L.n_markers, 3))
    for name, v in moves.items():
        i = L.index(name)
        d[i] = v
        if MIRROR[i] != i:
            d[MIRROR[i]] = (v[0], -v[1], -v[2]) if antisymmetric else (-v[0], v[1], v[2])
    return d


@pytest.fixture
def model() -> FaceModel:
    """A small hand-made model on the default layout: jaw open (symmetric), lateral jaw (antisymmetric), brows."""
    jaw_open = field(
        {
            "CHIN": (0, -1, -0.5),
            "JAW_L": (0.1, -0.8, -0.4),
            "LIP_LOWER_C": (0, -1, 0),
            "MOUTH_CORNER_L": (-0.2, -0.5, 0),
        }
    )
    lateral = field({"CHIN": (1, 0, 0), "JAW_L": (1, 0, -0.3), "LIP_LOWER_C": (1, 0, 0)}, antisymmetric=True)
    brows = field({"BROW_IN_L": (0, 1, 0), "BROW_MID_L": (0, 1, 0.1), "BROW_OUT_L": (0.1, 0.8, 0)})
    # already orthogonal: the fields touch disjoint markers or are of opposite symmetry
    comps = np.stack([f.ravel() for f in (jaw_open, lateral, brows)])
    comps /= np.linalg.norm(comps, axis=1, keepdims=True)
    meta = {
        "names": list(L.names),
        "source": "test_capture.trc",
        "layout": layout_to_json(L),
        "links": [[L.names[a], L.names[b]] for a, b in L.links],
    }
    return FaceModel(L.neutral.ravel(), comps, [5.0, 2.5, 1.2], [0.7, 0.2, 0.05], meta)


def test_symmetry_detected(model):
    ed = FaceEditor(model)
    assert ed.has_mirror
    np.testing.assert_array_equal(ed.symmetry, [1, -1, 1])


def test_symmetry_detected_on_the_fitted_default_model():
    from puppet.capture.formats import read_capture
    from puppet.face.fit import build_model
    from puppet.resources import synthetic_capture_path

    fitted, _ = build_model(read_capture(synthetic_capture_path()))
    ed = FaceEditor(fitted)
    assert ed.symmetry[0] == 1  # jaw open
    assert ed.symmetry[1] == -1  # lateral jaw


def test_marker_mirror_moves_with_it(model):
    ed = FaceEditor(model)
    i = L.index("MOUTH_CORNER_L")
    j = L.index("MOUTH_CORNER_R")
    before = ed.mean
    ed.move_marker(i, (2.0, -1.0, 3.0))
    after = ed.mean
    np.testing.assert_allclose(after[i] - before[i], [2.0, -1.0, 3.0])
    np.testing.assert_allclose(after[j] - before[j], [-2.0, -1.0, 3.0])
    others = np.setdiff1d(np.arange(L.n_markers), [i, j])
    np.testing.assert_array_equal(after[others], before[others])
    np.testing.assert_allclose(L.mirror(after), after, atol=1e-12)  # still symmetric


def test_marker_without_mirror_moves_alone(model):
    ed = FaceEditor(model)
    i, j = L.index("CHEEK_L"), L.index("CHEEK_R")
    before = ed.mean
    ed.move_marker(i, (1.0, 1.0, 1.0), mirror=False)
    np.testing.assert_allclose(ed.mean[i] - before[i], [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(ed.mean[j], before[j])
    ed.set_marker("CHEEK_R", (-50.0, 0.0, 80.0), mirror=False)
    np.testing.assert_array_equal(ed.mean[j], [-50.0, 0.0, 80.0])
    np.testing.assert_allclose(ed.mean[i] - before[i], [1.0, 1.0, 1.0])


def test_set_marker_puts_the_mirror_at_the_mirrored_place(model):
    ed = FaceEditor(model)
    ed.set_marker("TEMPLE_L", (70.0, 60.0, 50.0))
    np.testing.assert_array_equal(ed.mean[L.index("TEMPLE_R")], [-70.0, 60.0, 50.0])


def test_midline_marker_stays_on_the_midline(model):
    ed = FaceEditor(model)
    i = L.index("NOSE_TIP")
    before = ed.mean[i]
    ed.move_marker(i, (5.0, 2.0, 40.0))
    np.testing.assert_allclose(ed.mean[i], before + [0.0, 2.0, 40.0])
    assert ed.mean[i, 0] == 0.0
    ed.set_marker(i, (3.0, 1.0, 150.0))
    np.testing.assert_array_equal(ed.mean[i], [0.0, 1.0, 150.0])
    ed.move_marker(i, (3.0, 0.0, 0.0), mirror=False)  # without mirroring it may leave the plane
    assert ed.mean[i, 0] == 3.0


def test_symmetric_component_mirrors_x_negated(model):
    ed = FaceEditor(model)
    i, j = L.index("LIP_LOWER_L1"), L.index("LIP_LOWER_R1")
    before = ed.displacement(0)
    ed.move_component(0, i, (0.5, -2.0, 1.0))
    after = ed.displacement(0)
    np.testing.assert_allclose(after[i] - before[i], [0.5, -2.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(after[j] - before[j], [-0.5, -2.0, 1.0], atol=1e-12)
    ed.set_component(0, "MOUTH_CORNER_L", (-1.0, -3.0, 0.5))
    np.testing.assert_allclose(ed.displacement(0)[L.index("MOUTH_CORNER_R")], [1.0, -3.0, 0.5], atol=1e-12)
    # the field stays symmetric: equal to its mirror image
    d = ed.displacement(0)
    np.testing.assert_allclose(L.mirror(d), d, atol=1e-12)
    # a midline marker of a symmetric component moves only in y and z
    c = L.index("CHIN")
    ed.set_component(0, c, (2.0, -4.0, -1.0))
    np.testing.assert_allclose(ed.displacement(0)[c], [0.0, -4.0, -1.0], atol=1e-12)


def test_antisymmetric_component_mirrors_x_copied(model):
    ed = FaceEditor(model)
    i, j = L.index("JAW_L"), L.index("JAW_R")
    before = ed.displacement(1)
    ed.move_component(1, i, (0.5, 0.2, -0.3))
    after = ed.displacement(1)
    np.testing.assert_allclose(after[i] - before[i], [0.5, 0.2, -0.3], atol=1e-12)
    np.testing.assert_allclose(after[j] - before[j], [0.5, -0.2, 0.3], atol=1e-12)  # both sides go +x
    assert after[i, 0] > 0 and after[j, 0] > 0
    ed.set_component(1, "MOUTH_CORNER_L", (1.5, 0.1, 0.2))
    np.testing.assert_allclose(ed.displacement(1)[L.index("MOUTH_CORNER_R")], [1.5, -0.1, -0.2], atol=1e-12)
    d = ed.displacement(1)
    np.testing.assert_allclose(L.mirror(d), -d, atol=1e-12)  # still antisymmetric
    # a midline marker of an antisymmetric component moves only along x
    c = L.index("CHIN")
    ed.set_component(1, c, (2.0, -4.0, -1.0))
    np.testing.assert_allclose(ed.displacement(1)[c], [2.0, 0.0, 0.0], atol=1e-12)
    # without mirroring only the marker given changes
    before = ed.displacement(1)
    ed.move_component(1, i, (1.0, 0.0, 0.0), mirror=False)
    np.testing.assert_allclose(ed.displacement(1)[j], before[j], atol=0)


def test_symmetry_override(model):
    ed = FaceEditor(model)
    ed.set_symmetry(1, 1)
    ed.set_component(1, "JAW_L", (1.0, 0.0, 0.0))
    np.testing.assert_allclose(ed.displacement(1)[L.index("JAW_R")], [-1.0, 0.0, 0.0], atol=1e-12)
    with pytest.raises(ValueError):
        ed.set_symmetry(1, 0)


def test_component_edit_changes_markers(model):
    ed = FaceEditor(model)
    c = np.array([1.5, 0.0, 0.0])
    i = L.index("CHIN")
    ed.set_component(0, i, (0.0, -10.0, 0.0))
    np.testing.assert_allclose(ed.markers(c)[i], ed.mean[i] + [0.0, -15.0, 0.0], atol=1e-12)
    batch = ed.markers(np.stack([c, 2 * c]))
    assert batch.shape == (2, L.n_markers, 3) and batch.dtype == np.float64


def test_undo_restores_exactly_and_redo_reapplies(model):
    ed = FaceEditor(model)
    mean0, disp0 = ed.mean, ed.displacements
    assert not ed.can_undo and not ed.can_redo
    ed.move_marker("CHEEK_L", (0.1, 0.2, 0.3))
    ed.move_component(0, "CHIN", (0.0, -0.7, 0.1))
    mean1, disp1 = ed.mean, ed.displacements
    assert ed.can_undo
    assert ed.undo()
    np.testing.assert_array_equal(ed.mean, mean1)
    assert ed.undo()
    np.testing.assert_array_equal(ed.mean, mean0)
    np.testing.assert_array_equal(ed.displacements, disp0)
    assert not ed.can_undo and ed.can_redo
    assert not ed.undo()
    assert ed.redo() and ed.redo()
    np.testing.assert_array_equal(ed.mean, mean1)
    np.testing.assert_array_equal(ed.displacements, disp1)
    assert not ed.redo()


def test_stroke_undoes_in_one_step(model):
    ed = FaceEditor(model)
    mean0 = ed.mean
    with ed.stroke():
        for _ in range(50):
            ed.move_marker("BROW_OUT_L", (0.013, 0.07, -0.01))  # a drag: many small moves
        ed.set_marker("BROW_OUT_L", (50.0, 50.0, 80.0))
    mean1 = ed.mean
    ed.begin_stroke()
    ed.move_marker("NOSE_TIP", (0.0, 1.0, 0.0))
    ed.move_marker("NOSE_TIP", (0.0, 1.0, 0.0))
    ed.end_stroke()
    assert ed.undo()
    np.testing.assert_array_equal(ed.mean, mean1)
    assert ed.undo()
    np.testing.assert_array_equal(ed.mean, mean0)
    assert not ed.can_undo
    assert ed.redo()
    np.testing.assert_array_equal(ed.mean, mean1)


def test_empty_stroke_adds_no_step(model):
    ed = FaceEditor(model)
    with ed.stroke():
        pass
    with ed.stroke():
        ed.move_marker("CHIN", (0.0, 1.0, 0.0))
        ed.move_marker("CHIN", (0.0, -1.0, 0.0))  # back where it was (exactly: 1.0 is exact in binary)
    assert not ed.can_undo


def test_new_edit_clears_redo(model):
    ed = FaceEditor(model)
    ed.move_marker("CHIN", (0.0, -1.0, 0.0))
    ed.undo()
    assert ed.can_redo
    ed.move_marker("JAW_L", (1.0, 0.0, 0.0))
    assert not ed.can_redo
    assert not ed.redo()


def test_history_is_bounded(model):
    ed = FaceEditor(model, history=5)
    for _ in range(12):
        ed.move_marker("CHIN", (0.0, 0.5, 0.0))
    steps = 0
    while ed.undo():
        steps += 1
    assert steps == 5


def test_to_model(model):
    ed = FaceEditor(model)
    ed.move_marker("NOSE_TIP", (0.0, 0.0, 60.0))
    ed.move_component(0, "LIP_LOWER_C", (0.0, -3.0, 0.0))
    new = ed.to_model()
    np.testing.assert_array_equal(new.mean.reshape(-1, 3), ed.mean)
    np.testing.assert_allclose((new.components * new.stddev[:, None]).reshape(ed.k, -1, 3), ed.displacements)
    np.testing.assert_array_equal(new.stddev, model.stddev)
    np.testing.assert_array_equal(new.explained_variance_ratio, model.explained_variance_ratio)
    np.testing.assert_array_equal(new.limits, model.limits)
    assert new.max_norm == model.max_norm
    assert new.metadata["kind"] == "new_face" and new.metadata["edited"] is True
    assert new.metadata["derived_from"] == {
        "source": "test_capture.trc",
        "model_sha256": model.hash(),
        "names": list(L.names),
    }
    assert new.metadata["links"] == model.metadata["links"]
    np.testing.assert_allclose(new.markers(np.array([1.0, 0.0, 0.0])), ed.markers(np.array([1.0, 0.0, 0.0])))
    # the source model is untouched
    np.testing.assert_array_equal(model.mean, L.neutral.ravel())


def test_save_load_round_trip_exactly(model, tmp_path):
    ed = FaceEditor(model)
    with ed.stroke():
        ed.move_marker("NOSE_TIP", (0.0, 3.3, 61.7))
        ed.move_marker("CHEEK_L", (7.1, -2.9, -11.3))
        ed.move_component(0, "CHIN", (0.0, -2.345, 0.6789))
        ed.set_component(1, "JAW_L", (1.111, 0.222, -0.333))
    path = ed.save(tmp_path / "new_face.npz")
    loaded = FaceEditor.load(path)
    a, b = ed.to_model(), loaded.to_model()
    for name in ("mean", "components", "stddev", "explained_variance_ratio", "limits"):
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name))
    assert b.max_norm == a.max_norm
    np.testing.assert_array_equal(loaded.mean, ed.mean)
    np.testing.assert_array_equal(loaded.displacements, ed.displacements)
    np.testing.assert_array_equal(loaded.symmetry, ed.symmetry)
    assert b.metadata["derived_from"] == a.metadata["derived_from"]
    assert b.metadata["derived_from"]["model_sha256"] == model.hash()  # still names the captured model
    assert b.metadata["kind"] == "new_face"
    assert b.hash() == a.hash()
    # the face file is an ordinary model file too
    as_model = FaceModel.load(path)
    np.testing.assert_array_equal(as_model.components, a.components)
    # and saving what was loaded writes the same arrays again
    again = FaceModel.load(loaded.save(tmp_path / "again"))
    np.testing.assert_array_equal(again.mean, a.mean)
    np.testing.assert_array_equal(again.components, a.components)


def test_bad_arguments(model):
    ed = FaceEditor(model)
    with pytest.raises(ValueError):
        ed.move_marker(0, (1.0, 2.0))
    with pytest.raises(ValueError):
        ed.move_marker(0, (np.nan, 0.0, 0.0))
    with pytest.raises(IndexError):
        ed.move_marker(L.n_markers, (0.0, 0.0, 0.0))
    with pytest.raises(IndexError):
        ed.move_component(3, 0, (0.0, 0.0, 0.0))
    with pytest.raises(KeyError):
        ed.move_marker("EAR_L", (0.0, 0.0, 0.0))
    with pytest.raises(RuntimeError):
        ed.end_stroke()


def test_without_a_layout_nothing_mirrors():
    rng = np.random.default_rng(0)
    m = FaceModel.fit(rng.standard_normal((50, 12)), k=3)
    ed = FaceEditor(m)
    assert not ed.has_mirror
    ed.move_marker(0, (1.0, 1.0, 1.0))
    np.testing.assert_allclose(ed.mean[0] - m.mean[:3], [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(ed.mean[1:], m.mean.reshape(-1, 3)[1:])
