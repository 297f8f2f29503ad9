"""``facepuppet analyze`` on trackers' landmark captures (MediaPipe FaceMesh 468, OpenFace's iBUG 68): the
components read in words, the top landmarks named by region, and long landmark lists said in a line."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from puppet.capture.capture import Capture
from puppet.capture.formats import read_capture, write_capture
from puppet.capture.landmarks import JAW, LOWER_LIP_BODY, MOUTH_CORNERS, ibug_layout, mediapipe_layout
from puppet.cli.capture import NAMES_SHOWN, _name_list
from puppet.cli.main import main
from tests.shared_data import SHARED_DATA

GRID_CLIPS = sorted((SHARED_DATA / "speech-landmarks").glob("*_mp468.csv"))
OPENING_WORDS = ("opens the jaw", "opens the mouth")


def _to_image(points_mm: np.ndarray, yaw_deg: float = 10.0) -> np.ndarray:
    """Layout-frame mm (y up, z forward) to a tracker's image axes (x right, y down, z away), head turned."""
    a = np.deg2rad(yaw_deg)
    turn = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    return points_mm @ turn.T * np.array([2.0, -2.0, -2.0]) + np.array([320.0, 260.0, 0.0])


def _talking_face(neutral: np.ndarray, weights: np.ndarray, lids: list[int], n: int, seed: int):
    """Frames (n, M, 3) of a face opening its jaw (``weights`` per landmark, 12 mm at most) and blinking now and
    then, with tracking noise and a little head motion; returns the frames (layout frame) and the opening."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 25.0
    opening = np.clip(np.sin(2 * np.pi * 0.9 * t), 0, None) + 0.2 * rng.random(n)
    blink = (np.sin(2 * np.pi * 0.3 * t + 1.0) > 0.9).astype(float)
    face = np.broadcast_to(neutral, (n, *neutral.shape)).copy()
    face[:, :, 1] -= 12.0 * opening[:, None] * weights
    face[:, :, 2] -= 3.0 * opening[:, None] * weights
    face[:, lids, 1] -= 3.5 * blink[:, None]
    face += rng.normal(0.0, 0.15, face.shape)
    face += rng.normal(0.0, 1.0, (n, 1, 3)).cumsum(axis=0) * 0.2  # the head drifts
    return face, opening


def _mediapipe_csv(path: Path, n: int = 150, seed: int = 0, unseen=(), gaps=()) -> np.ndarray:
    """A landmark CSV (``frame,time_s,x0,...``) of a synthetic MediaPipe face talking; returns the opening."""
    mp = mediapipe_layout()
    w = np.zeros(468)
    w[list(JAW)] = 1.0
    w[list(LOWER_LIP_BODY)] = 0.85
    w[[mp.index(n) for n in mp.regions["lower_lip"]]] = 0.85
    w[list(MOUTH_CORNERS)] = 0.4
    lids = [159, 160, 158, 161, 157, 386, 387, 385, 388, 384]
    face, opening = _talking_face(mp.neutral, w, lids, n, seed)
    frames = _to_image(face)
    for i in unseen:
        frames[:, i] = np.nan
    for k, i in enumerate(gaps):
        frames[20 + k : 26 + k, i] = np.nan
    cap = Capture(frames=frames, names=list(mp.names), rate=25.0, units="px")
    write_capture(cap, path, format="landmarks")
    return opening


def _openface_csv(path: Path, n: int = 200, seed: int = 1) -> np.ndarray:
    """An OpenFace FeatureExtraction CSV (68 iBUG landmarks, camera mm) of a synthetic face talking."""
    ib = ibug_layout("OF")
    w = np.zeros(68)
    for i in range(4, 13):
        w[i] = 1.0 - abs(i - 8) / 6.0
    w[[55, 56, 57, 58, 59, 65, 66, 67]] = 0.9
    w[[48, 54, 60, 64]] = 0.4
    face, opening = _talking_face(ib.neutral, w, [37, 38, 43, 44], n, seed)
    camera = face * np.array([1.0, -1.0, -1.0]) + np.array([20.0, -30.0, 600.0])
    write_capture(Capture(frames=camera, names=list(ib.names), rate=30.0, units="mm"), path, format="openface")
    return opening


def _analyze(capsys, *args: str) -> list[str]:
    assert main(["analyze", *map(str, args)]) == 0
    return capsys.readouterr().out.splitlines()


def _line(lines: list[str], start: str) -> str:
    return next(line for line in lines if line.startswith(start))


def _pc1(path: Path) -> np.ndarray:
    with open(path) as fh:
        rows = list(csv.reader(fh))
    assert rows[0][2] == "pc1"
    return np.array([float(r[2]) for r in rows[1:]])


def test_a_mediapipe_capture_reads_in_words(tmp_path, capsys):
    opening = _mediapipe_csv(tmp_path / "mp.csv")
    lines = _analyze(capsys, tmp_path / "mp.csv", "--scores", tmp_path / "s.csv", "--show", "3")
    assert "150 frames, 468 landmarks (MediaPipe layout), 25 fps, px" in lines[0]
    assert _line(lines, "head stabilised on:") == "head stabilised on: all 468 landmarks"
    pc1 = _line(lines, "PC1 (")
    assert "opens the jaw" in pc1
    tops = lines[lines.index(pc1) + 1]
    assert "(L" in tops and ("chin (L" in tops or "lower lip (L" in tops or "jaw (L" in tops)
    assert " down" in tops  # read upright: the tracker's y points down
    assert "moves L" not in "\n".join(lines)
    assert np.corrcoef(_pc1(tmp_path / "s.csv"), opening)[0, 1] > 0.95
    assert sum(line.startswith("PC") for line in lines) == 3
    assert max(len(line) for line in lines) < 400


def test_an_openface_capture_reads_in_words(tmp_path, capsys):
    opening = _openface_csv(tmp_path / "of.csv")
    assert read_capture(tmp_path / "of.csv").names[:2] == ["OF0", "OF1"]
    lines = _analyze(capsys, tmp_path / "of.csv", "--scores", tmp_path / "s.csv", "--show", "2")
    assert "68 landmarks (iBUG 68 layout)" in lines[0]
    pc1 = _line(lines, "PC1 (")
    assert "opens the jaw" in pc1
    assert "chin (OF8)" in lines[lines.index(pc1) + 1]
    assert "closes the eyes (blink)" in _line(lines, "PC2 (")
    assert np.corrcoef(_pc1(tmp_path / "s.csv"), opening)[0, 1] > 0.95


def test_long_landmark_lists_are_said_in_a_line(tmp_path, capsys):
    unseen = list(range(300, 320))
    gapped = list(range(100, 115))
    _mediapipe_csv(tmp_path / "mp.csv", unseen=unseen, gaps=gapped)
    lines = _analyze(capsys, tmp_path / "mp.csv", "--show", "1")
    dropped = _line(lines, "dropped 20 marker(s) never seen in the capture:")
    assert "L300, L301" in dropped and "and 12 more (--keep-unseen refuses)" in dropped and "L319" not in dropped
    assert "landmarks (MediaPipe layout)" in lines[0]  # 448 of the 468 still read as MediaPipe
    gap_lines = [line for line in lines if line.startswith("  ") and not line.startswith("    ")]
    assert len(gap_lines) <= 8
    assert gap_lines[-1].startswith("  and ") and "more markers with gaps" in gap_lines[-1]
    assert _line(lines, "head stabilised on:") == "head stabilised on: all 448 landmarks"
    assert "opens the jaw" in _line(lines, "PC1 (")


def test_the_layouts_rigid_set_is_named_as_such(tmp_path, capsys):
    _mediapipe_csv(tmp_path / "mp.csv")
    rigid = ",".join(mediapipe_layout().rigid)
    lines = _analyze(capsys, tmp_path / "mp.csv", "--rigid", rigid, "--show", "1")
    assert _line(lines, "head stabilised on:") == "head stabilised on: the 12 rigid ones of the MediaPipe layout"
    assert "opens the jaw" in _line(lines, "PC1 (")


def test_name_list_summaries():
    names = [f"L{i}" for i in range(468)]
    mp = mediapipe_layout()
    assert _name_list(names, names, mp) == "all 468 landmarks"
    assert _name_list(list(mp.rigid), names, mp) == "the 12 rigid ones of the MediaPipe layout"
    some = names[:40]
    assert _name_list(some, names, mp) == f"{', '.join(some[: NAMES_SHOWN - 4])} and {40 - NAMES_SHOWN + 4} more"
    assert _name_list(["A", "B"], ["A", "B"], None) == "A, B"  # a short list is said in full
    many = [f"M{i}" for i in range(30)]
    assert _name_list(many, many, None) == "all 30 markers"


@pytest.mark.skipif(not GRID_CLIPS, reason="GRID MediaPipe landmark clips not in ../shared/data/speech-landmarks")
@pytest.mark.parametrize("path", GRID_CLIPS, ids=lambda p: p.name)
def test_real_speech_reads_pc1_as_the_mouth_opening(tmp_path, capsys, path):
    """Three GRID speakers tracked by MediaPipe: PC1 opens the jaw or the mouth, and its scores follow the
    inner lips' opening (landmarks 13 and 14; r = 0.87, 0.97, 0.98 on bbaf2n, lbax4n, swiz3n)."""
    lines = _analyze(capsys, path, "--scores", tmp_path / "s.csv", "--show", "3")
    assert "468 landmarks (MediaPipe layout)" in lines[0]
    assert _line(lines, "head stabilised on:") == "head stabilised on: all 468 landmarks"
    pc1 = _line(lines, "PC1 (")
    assert any(words in pc1 for words in OPENING_WORDS), pc1
    tops = lines[lines.index(pc1) + 1]
    assert "lower lip (L" in tops or "chin (L" in tops, tops
    cap = read_capture(path)
    opening = np.linalg.norm(cap.frames[:, 13] - cap.frames[:, 14], axis=1)
    r = np.corrcoef(_pc1(tmp_path / "s.csv"), opening)[0, 1]
    assert r >= 0.8, f"PC1 follows the lip opening with r = {r:.3f}"
    assert len(lines) < 40


def test_a_mediapipe_model_is_drawn_upright(tmp_path):
    # the capture is in image axes (y down): the plot turns it into the layout's frame, chin below the nose
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt
    from matplotlib.quiver import Quiver

    from puppet.face.fit import build_model
    from puppet.face.plot import model_figure

    path = tmp_path / "talk_mp468.csv"
    _mediapipe_csv(path)
    model, _ = build_model(read_capture(path))
    fig = model_figure(model, 2)
    try:
        front = next(a for a in fig.axes if any(isinstance(c, Quiver) for c in a.collections) and
                     "front" in a.get_xlabel())  # fmt: skip
        q = next(c for c in front.collections if isinstance(c, Quiver))
        xy = np.asarray(q.get_offsets())
        chin, nose = model.names.index("L152"), model.names.index("L4")
        assert xy[chin, 1] < xy[nose, 1]  # up is up
        assert q.V[chin] < 0  # and PC1 opens the jaw: the chin's arrow points down
    finally:
        plt.close(fig)
