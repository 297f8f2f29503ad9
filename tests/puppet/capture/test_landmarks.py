"""The trackers' landmark layouts (MediaPipe FaceMesh 468, iBUG 68): sane index sets, a symmetric canonical
neutral, recognition by name, and the rotation that reads a y-down capture in the layout's frame."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from puppet.capture import landmarks as lm
from puppet.capture.layout import DEFAULT_LAYOUT, layout_from_json, layout_to_json
from puppet.face.fit import layout_for
from tests.shared_data import MEDIAPIPE

READING_REGIONS = ("jaw", "upper_lip", "lower_lip", "mouth_corners", "cheeks", "brows", "eyes")

MEDIAPIPE_SETS = {
    name: getattr(lm, name)
    for name in (
        "LIPS_OUTER_UPPER", "LIPS_OUTER_LOWER", "LIPS_INNER_UPPER", "LIPS_INNER_LOWER", "RIGHT_EYE_UPPER",
        "RIGHT_EYE_LOWER", "LEFT_EYE_UPPER", "LEFT_EYE_LOWER", "RIGHT_BROW_UPPER", "RIGHT_BROW_LOWER",
        "LEFT_BROW_UPPER", "LEFT_BROW_LOWER", "NOSE", "FACE_OVAL", "MOUTH_CORNERS", "UPPER_LIP_BODY",
        "LOWER_LIP_BODY", "JAW", "CHIN", "CHEEKS", "FOREHEAD", "RIGID",
    )
}  # fmt: skip


def layouts():
    return [lm.mediapipe_layout(), lm.ibug_layout("OF"), lm.ibug_layout("L")]


def test_mediapipe_index_sets_are_in_range_and_without_repeats():
    for name, idx in MEDIAPIPE_SETS.items():
        assert all(0 <= i < lm.MEDIAPIPE_N for i in idx), name
        assert len(set(idx)) == len(idx), name
    assert len(lm.FACE_OVAL) == 36 and len(lm.NOSE) == 24
    assert all(0 <= i < lm.MEDIAPIPE_N for i in lm.IBUG_TO_MEDIAPIPE) and len(lm.IBUG_TO_MEDIAPIPE) == 68
    for region in lm.IBUG_REGIONS.values():
        assert all(0 <= i < 68 for i in region)
    covered = sorted(i for region in lm.IBUG_REGIONS.values() for i in region)
    assert covered == list(range(68))  # every iBUG point in exactly one region


@pytest.mark.parametrize("layout", layouts(), ids=lambda lay: f"{lay.title}-{lay.names[0]}")
def test_regions_are_disjoint_symmetric_and_keyed_as_the_reading_reads(layout):
    assert set(READING_REGIONS) <= set(layout.regions)
    for a, b in itertools.combinations(layout.regions, 2):
        assert not set(layout.regions[a]) & set(layout.regions[b]), (a, b)
    mirror = layout.mirror_index()
    for key, members in layout.regions.items():
        idx = layout.indices(members)
        assert set(mirror[idx]) == set(idx), key  # each region is its own mirror image
        x = layout.neutral[idx, 0]
        assert (x > 0).sum() == (x < 0).sum(), key
    rigid = layout.rigid_indices()
    assert set(mirror[rigid]) == set(rigid) and len(rigid) >= 9
    assert not set(layout.rigid) & set(layout.regions["jaw"] + layout.regions["lower_lip"])


def test_the_canonical_neutral_is_a_symmetric_face_in_the_layout_frame():
    mp = lm.mediapipe_layout()
    v = mp.neutral
    assert v.shape == (468, 3) and len(mp.pairs) == 220 and len(mp.midline) == 28
    np.testing.assert_allclose(mp.mirror(v), v, atol=1e-9)
    assert v[13, 1] > v[14, 1] and v[0, 1] > v[17, 1]  # upper lip above the lower (y up)
    assert int(np.argmin(v[:, 1])) == 152 and int(np.argmax(v[:, 2])) == 4  # chin lowest, nose tip in front
    assert v[291, 0] > 0 > v[61, 0]  # x toward the subject's left
    for left, right in ((lm.LEFT_EYE_UPPER, lm.RIGHT_EYE_UPPER), (lm.LEFT_BROW_UPPER, lm.RIGHT_BROW_UPPER)):
        assert (v[list(left), 0] > 0).all() and (v[list(right), 0] < 0).all()
    assert v[list(lm.UPPER_LIP_BODY), 1].mean() > v[list(lm.LOWER_LIP_BODY), 1].mean()
    ib = lm.ibug_layout()
    np.testing.assert_allclose(ib.neutral, v[list(lm.IBUG_TO_MEDIAPIPE)])
    assert ib.mirror_index()[48] == 54 and ib.mirror_index()[36] == 45 and ib.mirror_index()[8] == 8
    assert ib.neutral[54, 0] > 0 and ib.neutral[62, 1] > ib.neutral[66, 1]


def test_the_ibug_table_is_the_rigs():
    from puppet.face.rig import MEDIAPIPE_68

    assert lm.IBUG_TO_MEDIAPIPE == MEDIAPIPE_68


@pytest.mark.skipif(not MEDIAPIPE.is_file(), reason="MediaPipe canonical mesh not in ../shared/data/mesh")
def test_the_embedded_neutral_is_mediapipes_canonical_face():
    from puppet.face.meshbind import load_mesh

    verts, _ = load_mesh(MEDIAPIPE)
    np.testing.assert_allclose(lm.mediapipe_layout().neutral, np.asarray(verts) * 10.0, atol=0.006)  # cm -> mm


def test_labels_say_where_a_landmark_is():
    mp = lm.mediapipe_layout()
    assert mp.label("L14") == "lower lip" and mp.label("L13") == "upper lip"
    assert mp.label("L159") == "right upper eyelid" and mp.label("L386") == "left upper eyelid"
    assert mp.label("L61") == "right mouth corner" and mp.label("L291") == "left mouth corner"
    assert mp.label("L152") == "chin" and mp.label("L4") == "nose"
    assert mp.label("L164").startswith("near the ")  # a vertex in no region
    assert mp.label("L470") == "L470"  # an iris point: no words
    assert len(mp.labels) == 468
    ib = lm.ibug_layout()
    assert (ib.label("OF8"), ib.label("OF48"), ib.label("OF37")) == (
        "chin",
        "right mouth corner",
        "right upper eyelid",
    )


def test_layout_for_knows_the_layouts_by_their_names_in_any_order():
    rng = np.random.default_rng(0)
    mp = [f"L{i}" for i in range(468)]
    assert layout_for(list(rng.permutation(mp))) is lm.mediapipe_layout()
    assert layout_for(mp + [f"L{i}" for i in range(468, 478)]) is lm.mediapipe_layout()  # with the irises
    few_dropped = [n for n in mp if n not in {"L5", "L100", "L200", "L300"}]
    assert layout_for(few_dropped) is lm.mediapipe_layout()
    assert layout_for(mp[:300]) is None  # most of the face missing: not read as MediaPipe
    assert layout_for([*mp, "EXTRA"]) is None
    assert layout_for([f"OF{i}" for i in range(67, -1, -1)]) is lm.ibug_layout("OF")
    assert layout_for([f"L{i}" for i in range(68)]) is lm.ibug_layout("L")
    assert layout_for([f"L{i}" for i in range(100)]) is None
    assert layout_for(list(DEFAULT_LAYOUT.names)) is DEFAULT_LAYOUT
    assert layout_for(["A", "B", "C"]) is None


def test_a_landmark_layout_goes_into_a_models_metadata_and_back():
    mp = lm.mediapipe_layout()
    back = layout_from_json(layout_to_json(mp))
    assert back.names == mp.names and back.rigid == mp.rigid and back.regions == mp.regions
    np.testing.assert_array_equal(back.mirror_index(), mp.mirror_index())
    assert len(mp.links) > 100 and mp.triangles.shape == (0, 3)


def test_face_rotation_reads_an_image_capture_upright():
    """A face in image axes (y down, z away from the camera), turned 20 degrees: the rotation found from its
    mean brings a downward image motion back to the layout's down."""
    mp = lm.mediapipe_layout()
    a = np.deg2rad(20)
    turn = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    to_image = np.diag([1.0, -1.0, -1.0]) @ turn
    face = 2.5 * mp.neutral @ to_image.T + np.array([320.0, 240.0, 0.0])
    rot = lm.face_rotation(mp, list(mp.names), face)
    np.testing.assert_allclose(rot @ to_image, np.eye(3), atol=1e-9)
    jaw_down_in_image = to_image @ np.array([0.0, -1.0, 0.0])
    np.testing.assert_allclose(rot @ jaw_down_in_image, [0.0, -1.0, 0.0], atol=1e-9)
    np.testing.assert_array_equal(
        lm.face_rotation(DEFAULT_LAYOUT, list(DEFAULT_LAYOUT.names), face[:39]), np.eye(3)
    )


def test_skull_relative_takes_off_the_rigid_landmarks_shift():
    mp = lm.mediapipe_layout()
    disp = np.zeros((468, 3))
    disp[:, 1] = 1.0  # the whole head moved up
    disp[list(lm.JAW), 1] -= 3.0
    rel = lm.skull_relative(mp, list(mp.names), disp)
    np.testing.assert_allclose(rel[list(lm.RIGID)], 0.0)
    np.testing.assert_allclose(rel[list(lm.JAW), 1], -3.0)
    np.testing.assert_array_equal(
        lm.skull_relative(DEFAULT_LAYOUT, list(DEFAULT_LAYOUT.names), disp[:39]), disp[:39]
    )
