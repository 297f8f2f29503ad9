"""ARKit blendshape names: their spellings, and the mapping onto the shipped ICT head's shapes and back."""

from __future__ import annotations

import numpy as np
import pytest

from puppet.capture.arkit import (
    APPLE_NAMES,
    APPLE_RAW_VALUES,
    ARKIT_NAMES,
    arkit_from_rig,
    canonical,
    rig_targets,
    rig_weights,
)
from puppet.capture.formats.livelinkface import read
from puppet.capture.weights import WeightCapture
from puppet.resources import data_path


@pytest.fixture(scope="module")
def ict():
    with np.load(data_path("ict_head.npz")) as d:
        return {k: d[k] for k in ("names", "neutral", "deltas", "landmark_vertices")}


@pytest.fixture(scope="module")
def rig_names(ict) -> list[str]:
    return [str(n) for n in ict["names"]]


def test_the_52_names_are_the_live_link_face_header():
    header = data_path("livelinkface_sentien.csv").read_text().splitlines()[0].split(",")
    assert tuple(header[2:54]) == ARKIT_NAMES
    assert len(ARKIT_NAMES) == len(set(ARKIT_NAMES)) == 52
    assert APPLE_NAMES[:2] == ("eyeBlinkLeft", "eyeLookDownLeft") and "jawOpen" in APPLE_NAMES
    assert "eyeBlink_L" in APPLE_RAW_VALUES and "jawLeft" in APPLE_RAW_VALUES and "browInnerUp" in APPLE_RAW_VALUES


@pytest.mark.parametrize(
    ("spelling", "name"),
    [
        ("EyeBlinkLeft", "EyeBlinkLeft"),
        ("eyeBlinkLeft", "EyeBlinkLeft"),
        ("eyeBlink_L", "EyeBlinkLeft"),
        ("EYEBLINKLEFT", "EyeBlinkLeft"),
        ("eye_blink_right", "EyeBlinkRight"),
        (" jawOpen ", "JawOpen"),
        ("blendShape.mouthSmileLeft", "MouthSmileLeft"),
        ("jawLeft", "JawLeft"),
        ("mouthRight", "MouthRight"),
        ("tongueOut", "TongueOut"),
        ("cheekPuff", "CheekPuff"),
        ("browInnerUp_L", None),  # the rig's half, not an ARKit name
        ("cheekRaiser_L", None),
        ("HeadYaw", None),
        ("Timecode", None),
        ("", None),
    ],
)
def test_canonical(spelling, name):
    assert canonical(spelling) == name


def test_every_spelling_is_canonical():
    for live, apple, raw in zip(ARKIT_NAMES, APPLE_NAMES, APPLE_RAW_VALUES, strict=True):
        assert canonical(live) == canonical(apple) == canonical(raw) == canonical(live.upper()) == live


@pytest.mark.parametrize(
    ("name", "targets"),
    [
        ("EyeBlinkLeft", ["eyeBlink_L"]),
        ("eyeBlinkRight", ["eyeBlink_R"]),
        ("MouthSmileRight", ["mouthSmile_R"]),
        ("JawLeft", ["jawLeft"]),  # a direction, not a side: no _L
        ("MouthLeft", ["mouthLeft"]),
        ("JawOpen", ["jawOpen"]),
        ("BrowInnerUp", ["browInnerUp_L", "browInnerUp_R"]),  # one ARKit shape, split on the rig
        ("CheekPuff", ["cheekPuff_L", "cheekPuff_R"]),
        ("TongueOut", []),  # the rig has no tongue
        ("cheekRaiser_L", ["cheekRaiser_L"]),  # a rig name passes through
        ("Nonsense", []),
    ],
)
def test_rig_targets_on_the_ict_head(rig_names, name, targets):
    assert rig_targets(name, rig_names) == targets


def test_every_arkit_shape_but_the_tongue_drives_the_rig(rig_names):
    used = {t for n in ARKIT_NAMES for t in rig_targets(n, rig_names)}
    assert [n for n in ARKIT_NAMES if not rig_targets(n, rig_names)] == ["TongueOut"]
    assert set(rig_names) - used == {"cheekRaiser_L", "cheekRaiser_R", "PupilDilate_L", "PupilDilate_R"}


def test_left_is_the_subjects_left_on_both_kits(ict, rig_names):
    """ICT's ``_L`` is on +x, the subject's left for a head looking along +z with y up, as ARKit's Left is."""
    neutral, deltas = ict["neutral"], ict["deltas"]
    nose = neutral[ict["landmark_vertices"][30]]
    assert nose[2] > 0.95 * neutral[:, 2].max()  # the nose tip is the most forward point: it looks along +z
    assert neutral[ict["landmark_vertices"][45], 0] > 0  # iBUG 45: the subject's left outer eye corner
    for name, sign in (("eyeBlink_L", 1), ("eyeBlink_R", -1), ("mouthSmile_L", 1), ("browOuterUp_R", -1)):
        d = deltas[rig_names.index(name)]
        assert np.sign(neutral[np.argmax(np.linalg.norm(d, axis=1)), 0]) == sign, name
    assert deltas[rig_names.index("jawLeft")][:, 0].mean() > 0  # the jaw moves to the subject's left


def test_rig_weights_from_the_shipped_performance(rig_names):
    cap = read(data_path("livelinkface_sentien.csv"))
    rw, unmapped = rig_weights(cap, rig_names)
    assert rw.shape == (1628, 57)
    assert unmapped == ["TongueOut"]
    col = rig_names.index
    np.testing.assert_array_equal(rw[:, col("eyeBlink_L")], cap.column("EyeBlinkLeft"))
    np.testing.assert_array_equal(rw[:, col("mouthSmile_R")], cap.column("MouthSmileRight"))
    np.testing.assert_array_equal(rw[:, col("jawLeft")], cap.column("JawLeft"))
    for side in ("_L", "_R"):
        np.testing.assert_array_equal(rw[:, col("browInnerUp" + side)], cap.column("BrowInnerUp"))
        np.testing.assert_array_equal(rw[:, col("cheekPuff" + side)], cap.column("CheekPuff"))
        assert not rw[:, col("cheekRaiser" + side)].any() and not rw[:, col("PupilDilate" + side)].any()

    back = arkit_from_rig(rw, rig_names)
    assert back.shape == (1628, 52)
    tongue = ARKIT_NAMES.index("TongueOut")
    keep = [k for k in range(52) if k != tongue]
    np.testing.assert_array_equal(back[:, keep], cap.weights[:, keep])
    assert not back[:, tongue].any()


def test_rig_weights_any_spelling_and_missing_values(rig_names):
    w = np.array([[0.5, 0.25, np.nan, 1.0], [0.0, 1.0, 0.5, 0.0]])
    cap = WeightCapture(weights=w, names=["eyeBlinkLeft", "cheekPuff", "jaw_open", "tongueOut"], rate=60)
    rw, unmapped = rig_weights(cap, rig_names)
    assert unmapped == ["tongueOut"]
    assert rw[0, rig_names.index("eyeBlink_L")] == 0.5
    assert rw[1, rig_names.index("cheekPuff_R")] == 1.0
    assert np.isnan(rw[0, rig_names.index("jawOpen")]) and rw[1, rig_names.index("jawOpen")] == 0.5
    assert np.count_nonzero(np.nan_to_num(rw[0], nan=1.0)) == 4  # eyeBlink_L, cheekPuff_L/_R, jawOpen (NaN)


def test_rig_weights_refuses_two_drivers_of_one_shape(rig_names):
    cap = WeightCapture(weights=np.zeros((2, 2)), names=["JawOpen", "jawOpen"], rate=60)
    with pytest.raises(ValueError, match="both drive the rig shape 'jawOpen'"):
        rig_weights(cap, rig_names)


def test_arkit_from_rig_means_the_two_sides(rig_names):
    w = np.zeros(len(rig_names))
    w[rig_names.index("browInnerUp_L")] = 0.2
    w[rig_names.index("browInnerUp_R")] = 0.6
    w[rig_names.index("cheekPuff_L")] = np.nan  # one side missing: the other one
    w[rig_names.index("cheekPuff_R")] = 0.4
    w[rig_names.index("eyeBlink_R")] = 0.9
    out = arkit_from_rig(w, rig_names)
    assert out.shape == (52,)
    assert out[ARKIT_NAMES.index("BrowInnerUp")] == pytest.approx(0.4)
    assert out[ARKIT_NAMES.index("CheekPuff")] == pytest.approx(0.4)
    assert out[ARKIT_NAMES.index("EyeBlinkRight")] == pytest.approx(0.9)
    assert out[ARKIT_NAMES.index("TongueOut")] == 0.0
    with pytest.raises(ValueError, match="rig names"):
        arkit_from_rig(np.zeros((3, 5)), rig_names)
