"""Format details: TRC quirks, CSV and OpenFace sniffing, text headers, C3D through ezc3d, real landmark data."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from puppet.capture.capture import Capture, CaptureError
from puppet.capture.formats import read_capture, write_capture
from puppet.capture.formats.text import rate_from_times

REPO_ROOT = Path(__file__).resolve().parents[4]
SPEECH = REPO_ROOT / ".." / "shared" / "data" / "speech-landmarks"

# ---------------------------------------------------------------- text


def test_text_without_headers_names_markers_and_assumes_15fps(tmp_path):
    path = tmp_path / "bare.txt"
    path.write_text("1 2 3 4 5 6\n7 8 9 nan 11 12\n")
    cap = read_capture(path)
    assert cap.names == ["M1", "M2"]
    assert cap.rate == 15.0 and cap.meta["rate_assumed"] is True
    assert cap.units == "mm"
    assert cap.missing.tolist() == [[False, False], [False, True]]
    np.testing.assert_array_equal(cap.frames[1, 0], [7, 8, 9])


def test_text_headers(tmp_path):
    path = tmp_path / "head.txt"
    path.write_text("# recorded in the lab\n# names: Nose Chin\n# rate: 60\n# units: cm\n\n1 2 3 4 5 6\r\n")
    cap = read_capture(path)
    assert cap.names == ["Nose", "Chin"] and cap.rate == 60.0 and cap.units == "cm"
    assert "rate_assumed" not in cap.meta


def test_text_writer_rejects_names_with_spaces(tmp_path, random_capture):
    cap = random_capture(names=["Left Eye", "Chin"])
    with pytest.raises(ValueError, match="whitespace"):
        write_capture(cap, tmp_path / "spaces.txt")


# ---------------------------------------------------------------- TRC


TRC_CORTEX = (
    "PathFileType\t4\t(X/Y/Z)\tface.trc\t\r\n"
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\t\r\n"
    "120.00\t120.00\t5\t3\tmm\t120.00\t101\t5\t\r\n"
    "Frame#\tTime\tHead\t\t\tChin\t\t\tLip\t\t\t\r\n"
    "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\tX3\tY3\tZ3\t\r\n"
    "\r\n"
    "101\t0.83333\t1.0\t2.0\t3.0\t4.0\t5.0\t6.0\t7.0\t8.0\t9.0\t\r\n"
    "102\t0.84167\t1.5\t2.5\t3.5\t\t\t\t7.5\t8.5\t9.5\t\r\n"
    "103\t0.85000\t1.0\t2.0\t3.0\tnan\tnan\tnan\t7.0\t8.0\t\t\r\n"
    "104\t0.85833\t1.0\t2.0\t3.0\t4.0\t5.0\t6.0\t\t\t\r\n"
)


def test_trc_cortex_style_file(tmp_path):
    path = tmp_path / "cortex.trc"
    path.write_bytes(TRC_CORTEX.encode())
    cap = read_capture(path)
    assert cap.names == ["Head", "Chin", "Lip"]
    assert cap.rate == 120.0 and cap.units == "mm"
    assert cap.n_frames == 4
    assert cap.start_time == pytest.approx(0.83333)
    assert cap.missing.tolist() == [
        [False, False, False],
        [False, True, False],
        [False, True, True],
        [False, False, True],
    ]
    np.testing.assert_array_equal(cap.frames[1, 2], [7.5, 8.5, 9.5])
    assert any("NumFrames says 5" in w and "4 frames" in w for w in cap.meta["warnings"])
    np.testing.assert_array_equal(cap.meta["frame_numbers"], [101, 102, 103, 104])
    assert cap.meta["trc"]["OrigDataStartFrame"] == "101"


OPENSIM_TRC = (
    "PathFileType  4\t(X/Y/Z)\tmotion_capture_walk.trc\n"
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
    "60.00\t\t60.00\t\t3\t\t2\t\tmm\t\t60.00\t\t1\t\t3\n"
    "Frame#\tTime\tR.ASIS\t\t\tL.ASIS\t\t\t\n"
    "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\t\n"
    "\n"
    "1\t0.000000\t1.0\t2.0\t3.0\t4.0\t5.0\t6.0\t\n"
    "2\t0.016667\t1.5\t2.5\t3.5\t\t\t\t\n"
    "3\t0.033333\t1.7\t2.7\t3.7\t4.7\t5.7\t6.7\n"
)


def test_trc_as_opensim_writes_it(tmp_path):
    # spaces after PathFileType, double tabs in the values line, trailing tabs, a missing last marker
    path = tmp_path / "walk.trc"
    path.write_text(OPENSIM_TRC)
    cap = read_capture(path)
    assert cap.names == ["R.ASIS", "L.ASIS"] and cap.units == "mm" and cap.rate == 60.0 and cap.n_frames == 3
    assert cap.missing.tolist() == [[False, False], [False, True], [False, False]]
    np.testing.assert_allclose(cap.frames[2, 1], [4.7, 5.7, 6.7])
    assert "warnings" not in cap.meta


def test_a_trc_header_number_that_is_not_finite_is_refused(tmp_path):
    path = tmp_path / "inf.trc"
    path.write_text(OPENSIM_TRC.replace("3\t\t2\t\tmm", "3\t\tinf\t\tmm"))
    with pytest.raises(CaptureError, match="NumMarkers is not a finite number") as info:
        read_capture(path)
    assert str(path) in str(info.value) and ":3:" in str(info.value)


def test_trc_without_blank_line_and_lf(tmp_path):
    text = TRC_CORTEX.replace("\r\n", "\n").replace("Z3\t\n\n", "Z3\t\n")
    path = tmp_path / "noblank.trc"
    path.write_text(text)
    cap = read_capture(path)
    assert cap.n_frames == 4 and cap.names == ["Head", "Chin", "Lip"]


def test_trc_round_trip_of_cortex_file(tmp_path, assert_same):
    src = tmp_path / "cortex.trc"
    src.write_bytes(TRC_CORTEX.encode())
    cap = read_capture(src)
    out = tmp_path / "again.trc"
    write_capture(cap, out)
    back = read_capture(out)
    assert_same(back, cap)
    assert back.start_time == pytest.approx(cap.start_time)
    assert "warnings" not in back.meta


# ---------------------------------------------------------------- CSV


def test_csv_named_colon_suffix_case_insensitive(tmp_path):
    path = tmp_path / "colon.csv"
    path.write_text(
        "Time,Nose:X,Nose:Y,Nose:Z,chin:x,chin:y,chin:z\n0.0,1,2,3,4,5,6\n0.02,1,2,3,,,\n0.04,1,2,3,4,5,6\n"
    )
    cap = read_capture(path)
    assert cap.names == ["Nose", "chin"]
    assert cap.rate == 50.0
    assert cap.missing.tolist() == [[False, False], [False, True], [False, False]]
    assert cap.meta["csv_dialect"] == "named"


def test_csv_named_without_time_assumes_15fps(tmp_path):
    path = tmp_path / "notime.csv"
    path.write_text("frame,A_x,A_y,A_z\n0,1,2,3\n1,4,5,6\n")
    cap = read_capture(path)
    assert cap.names == ["A"] and cap.rate == 15.0 and cap.meta["rate_assumed"] is True
    path.write_text("A_X,A_Y,A_Z\n1,2,3\n")
    assert read_capture(path).names == ["A"]


def test_csv_crlf_and_trailing_comma(tmp_path):
    path = tmp_path / "win.csv"
    path.write_bytes(b"frame,time_s,x0,y0,z0,\r\n0,0.0,1,2,3,\r\n1,0.04,4,5,6,\r\n")
    cap = read_capture(path)
    assert cap.names == ["L0"] and cap.rate == 25.0 and cap.units == "px"
    np.testing.assert_array_equal(cap.frames[:, 0], [[1, 2, 3], [4, 5, 6]])


def test_rate_from_times():
    assert rate_from_times(np.round(np.arange(100) / 30, 3)) == 30.0  # OpenFace's 3 decimals
    assert rate_from_times(np.round(np.arange(75) / 15, 4)) == 15.0
    assert rate_from_times(np.arange(50) * 1001 / 30000) == pytest.approx(30000 / 1001)
    t = np.arange(60) / 60.0
    assert rate_from_times(np.delete(t, [10, 30])) == 60.0  # dropped frames: the median step still holds
    assert rate_from_times(np.array([0.0])) is None
    assert rate_from_times(np.zeros(5)) is None


# ---------------------------------------------------------------- OpenFace


def _openface_file(path: Path, n: int = 6, fail: tuple[int, ...] = (2,)) -> np.ndarray:
    """A FeatureExtraction-shaped file (with the many other columns OpenFace writes) and its 3D landmarks."""
    rng = np.random.default_rng(3)
    xyz = rng.normal(0, 40, size=(n, 68, 3)) + [0, 0, 500]
    cols = ["frame", "face_id", "timestamp", "confidence", "success"]
    cols += [f"gaze_{e}_{a}" for e in (0, 1) for a in "xyz"] + ["gaze_angle_x", "gaze_angle_y"]
    cols += [f"eye_lmk_x_{i}" for i in range(56)]
    cols += ["pose_Tx", "pose_Ty", "pose_Tz", "pose_Rx", "pose_Ry", "pose_Rz"]
    cols += [f"{a}_{i}" for a in "xy" for i in range(68)]
    cols += [f"{a}_{i}" for a in "XYZ" for i in range(68)]
    cols += ["p_scale", "p_rx"] + [f"AU{k:02d}_r" for k in (1, 2, 4)] + [f"AU{k:02d}_c" for k in (1, 2, 4)]
    lines = [", ".join(cols)]
    for r in range(n):
        ok = r not in fail
        lead = [str(r + 1), "0", f"{r / 30:.3f}", "0.98" if ok else "0.03", "1" if ok else "0"]
        filler = ["0.5"] * (8 + 56 + 6 + 136)
        coords = [f"{v:.4f}" for v in xyz[r].T.reshape(-1)]
        tail = ["1.2", "0.1", "0.5", "0", "1.3", "1", "0", "1"]
        lines.append(", ".join(lead + filler + coords + tail))
    path.write_text("\n".join(lines) + "\n")
    return np.round(xyz, 4)


def test_openface_feature_extraction_file(tmp_path):
    path = tmp_path / "video.csv"
    xyz = _openface_file(path)
    cap = read_capture(path)
    assert cap.names == [f"OF{i}" for i in range(68)]
    assert cap.rate == 30.0 and cap.units == "mm"
    assert cap.missing[2].all() and not cap.missing[[0, 1, 3, 4, 5]].any()
    np.testing.assert_allclose(cap.frames[0], xyz[0], atol=1e-9)
    np.testing.assert_allclose(cap.frames[5], xyz[5], atol=1e-9)
    assert read_capture(path, format="openface").n_frames == 6


def test_openface_keeps_one_face(tmp_path):
    path = tmp_path / "multi.csv"
    _openface_file(path, n=4, fail=())
    lines = path.read_text().splitlines()
    lines[2] = lines[2].replace("2, 0, 0.033", "1, 1, 0.000", 1)
    path.write_text("\n".join(lines) + "\n")
    cap = read_capture(path)
    assert cap.n_frames == 3
    assert any("face_id" in w for w in cap.meta["warnings"])


# ---------------------------------------------------------------- C3D and ezc3d


@pytest.mark.parametrize("rate", [15.0, 60.0])
def test_c3d_written_file_reads_in_ezc3d(tmp_path, random_capture, rate):
    ezc3d = pytest.importorskip("ezc3d")
    cap = random_capture(seed=21, rate=rate)
    path = tmp_path / "ours.c3d"
    write_capture(cap, path)
    other = ezc3d.c3d(str(path))
    labels = [s.strip() for s in other["parameters"]["POINT"]["LABELS"]["value"]]
    assert labels == cap.names
    assert other["header"]["points"]["frame_rate"] == pytest.approx(rate)
    assert other["parameters"]["POINT"]["RATE"]["value"][0] == pytest.approx(rate)
    assert other["parameters"]["POINT"]["UNITS"]["value"][0].strip() == "mm"
    points = other["data"]["points"]  # (4, M, N)
    xyz = np.transpose(points[:3], (2, 1, 0))
    residual = other["data"]["meta_points"]["residuals"][0].T  # (N, M)
    np.testing.assert_array_equal(residual < 0, cap.missing)
    np.testing.assert_array_equal(np.isnan(xyz).any(axis=2), cap.missing)
    ok = ~cap.missing
    np.testing.assert_allclose(xyz[ok], cap.frames[ok], rtol=1e-6, atol=1e-4)


def test_c3d_written_by_ezc3d_reads_here(tmp_path):
    ezc3d = pytest.importorskip("ezc3d")
    rng = np.random.default_rng(8)
    n, m = 12, 3
    xyz = rng.normal(0, 50, size=(n, m, 3))
    xyz[4, 1] = np.nan
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c["parameters"]["POINT"]["LABELS"]["value"] = ("Nose", "Chin", "Brow")
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    pts = np.ones((4, m, n))
    pts[:3] = np.transpose(xyz, (2, 1, 0))
    c["data"]["points"] = pts
    path = tmp_path / "theirs.c3d"
    c.write(str(path))
    cap = read_capture(path)
    assert cap.names == ["Nose", "Chin", "Brow"] and cap.rate == 100.0 and cap.units == "mm"
    np.testing.assert_array_equal(cap.missing, np.isnan(xyz).any(axis=2))
    np.testing.assert_allclose(cap.frames, xyz, rtol=1e-6, atol=1e-4, equal_nan=True)


def test_c3d_read_raises_no_library_warnings(tmp_path, random_capture):
    path = tmp_path / "quiet.c3d"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        write_capture(random_capture(seed=1), path)
        read_capture(path)


# ---------------------------------------------------------------- real data


def test_real_mediapipe_track_mouth_moves():
    files = sorted(SPEECH.glob("*_mp468.csv"))
    if not files:
        pytest.skip(f"no real landmark tracks in {SPEECH}")
    cap = read_capture(files[0], format="landmarks")
    assert isinstance(cap, Capture)
    assert cap.n_markers == 468 and cap.n_frames > 10
    assert cap.rate == 25.0
    assert cap.names[13] == "L13" and cap.names[14] == "L14"
    opening = np.linalg.norm(cap.frames[:, cap.index("L13")] - cap.frames[:, cap.index("L14")], axis=1)
    assert np.isfinite(opening).all()
    assert opening.max() - opening.min() > 1.0  # px: the speaker opens and closes the mouth
    assert opening.std() > 0.2
    assert read_capture(files[0]).meta["csv_dialect"] == "landmarks"


def test_opensim_reads_every_trc_we_write_gaps_included(tmp_path):
    opensim = pytest.importorskip("opensim")
    rng = np.random.default_rng(5)
    frames = rng.normal(0, 50, (20, 4, 3))
    frames[3, 1] = np.nan  # a gap in the middle
    frames[5:8, 3] = np.nan  # the last marker missing: the row's last fields are empty
    frames[10] = np.nan  # a frame with nothing
    cap = Capture(frames, ["RASI", "LASI", "RPSI", "LPSI"], rate=100.0, units="mm")
    path = tmp_path / "ours.trc"
    write_capture(cap, path)
    table = opensim.TimeSeriesTableVec3(str(path))
    assert table.getNumRows() == 20 and list(table.getColumnLabels()) == cap.names
    assert float(table.getTableMetaDataAsString("DataRate")) == 100.0
    got = np.array(
        [[[table.getRowAtIndex(i)[j][a] for a in range(3)] for j in range(4)] for i in range(20)], dtype=np.float64
    )
    np.testing.assert_array_equal(np.isnan(got), np.isnan(frames))
    np.testing.assert_allclose(got, frames, atol=1e-6, equal_nan=True)
    times = np.array(table.getIndependentColumn())
    np.testing.assert_allclose(times, np.arange(20) / 100.0, atol=1e-6)


# what ezc3d reports for the real sample files (frames, points), or None where it refuses them
C3D_SAMPLES = {
    "Capture0002.c3d": (661, 18),
    "gait-pig.c3d": (142, 77),
    "basketball.c3d": (34, 22),
    "phasespace_sample.c3d": (701, 40),  # no POINT:USED: ezc3d sees 0 points, the header says 40
    "MACsample.c3d": (180, 33),  # MIPS, header scale unlike POINT:SCALE: ezc3d and the c3d package refuse it
    "sgi_real.c3d": (89, 36),  # MIPS: ezc3d refuses it, the c3d package reads it
}


@pytest.mark.parametrize("name", sorted(C3D_SAMPLES))
def test_real_c3d_files_read_with_their_counts(name):
    from tests.shared_data import SHARED_DATA

    path = SHARED_DATA / "c3d-samples" / name
    if not path.is_file():
        pytest.skip("the shared c3d samples are not here")
    cap = read_capture(path)
    assert (cap.n_frames, cap.n_markers) == C3D_SAMPLES[name]
    assert cap.rate > 0 and np.isfinite(cap.frames[~np.isnan(cap.frames)]).all()
    ezc3d = pytest.importorskip("ezc3d")
    try:
        points = ezc3d.c3d(str(path))["data"]["points"][:3].transpose(2, 1, 0)
    except RuntimeError:  # MIPS files: ezc3d cannot read them
        return
    if points.shape == cap.frames.shape:
        np.testing.assert_allclose(cap.frames, points, atol=1.2e-4, equal_nan=True)


def test_an_analog_only_c3d_is_the_one_error():
    from tests.shared_data import SHARED_DATA

    path = SHARED_DATA / "c3d-samples" / "ez_Kistler.c3d"
    if not path.is_file():
        pytest.skip("the shared c3d samples are not here")
    with pytest.raises(CaptureError, match="no 3D points"):
        read_capture(path)
