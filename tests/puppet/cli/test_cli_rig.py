"""``facepuppet analyze`` on real ARKit performances: the paper's PCA of the head's geometry through the rig."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from puppet.capture.formats import read_capture
from puppet.cli.main import main
from puppet.face.model import FaceModel
from puppet.resources import data_path
from tests.shared_data import SHARED_DATA

UNSEEN = SHARED_DATA / "arkit-captures" / "livelinkface_alex_rom_3.csv"


def _analyze(path: Path, tmp_path: Path, capsys) -> tuple[str, np.ndarray, FaceModel]:
    scores, model = tmp_path / "scores.csv", tmp_path / "model.npz"
    assert main(["analyze", str(path), "--scores", str(scores), "-o", str(model)]) == 0
    out = capsys.readouterr().out
    return out, np.loadtxt(scores, delimiter=",", skiprows=1), FaceModel.load(model)


def test_analyze_a_live_link_face_take_reads_pc1_as_the_jaw(tmp_path, capsys):
    path = data_path("livelinkface_sentien.csv")
    out, scores, model = _analyze(path, tmp_path, capsys)
    cap = read_capture(path)
    assert f"{cap.n_frames} frames" in out and "60 fps" in out and "head rotation kept" in out
    assert "PC1" in out and "opens the jaw" in out.split("PC2")[0] and "jawOpen" in out.split("PC2")[0]
    assert scores.shape == (cap.n_frames, 2 + model.k)  # one row a frame: frame, time, pc1..pck
    assert abs(np.corrcoef(scores[:, 2], cap.column("JawOpen"))[0, 1]) >= 0.9
    assert model.has_rig and "jawOpen" in model.rig_names and model.metadata["kind"] == "mesh"


@pytest.mark.skipif(not UNSEEN.is_file(), reason="the Live Link Face recordings are not in ../shared/data")
def test_pc1_follows_jaw_open_on_a_recording_the_tests_never_saw(tmp_path, capsys):
    out, scores, _ = _analyze(UNSEEN, tmp_path, capsys)
    cap = read_capture(UNSEEN)
    assert scores.shape[0] == cap.n_frames == 4030
    assert abs(np.corrcoef(scores[:, 2], cap.column("JawOpen"))[0, 1]) >= 0.9
    assert "opens the jaw" in out.split("PC2")[0]


def test_a_marker_capture_solved_onto_the_rig_reads_as_the_paper_does(capsys):
    from puppet.resources import synthetic_capture_path

    assert main(["analyze", str(synthetic_capture_path()), "--rig", "--show", "2"]) == 0
    out = capsys.readouterr().out
    assert "solved onto the rig: 2000 frames, 39 markers, mean residual" in out
    pc1, pc2 = out.split("PC1 (")[1].split("PC2 (")
    assert "opens the jaw" in pc1.splitlines()[0] and "jawOpen" in pc1
    assert "moves the jaw sideways" in pc2.splitlines()[0]


GRID = sorted((SHARED_DATA / "speech-landmarks").glob("*_mp468.csv"))


@pytest.mark.skipif(not GRID, reason="the GRID landmark clips are not in ../shared/data")
@pytest.mark.parametrize("clip", GRID, ids=lambda p: p.stem)
def test_real_speech_landmarks_solve_onto_the_rig_with_a_reported_residual(clip, capsys):
    assert main(["analyze", str(clip), "--rig", "--show", "1"]) == 0
    out = capsys.readouterr().out
    residual = float(out.split("mean residual ")[1].split(" mm")[0])
    assert 0 < residual < 5.0
    assert "opens the jaw" in out.split("PC1 (")[1].splitlines()[0]
