"""Every writer's output reads back as the same capture; the dispatch API picks formats by name or extension."""

from __future__ import annotations

import time

import numpy as np
import pytest

from puppet.capture.capture import Capture, CaptureError
from puppet.capture.formats import FORMATS, format_for, read_capture, write_capture

# (format name, file name): formats that keep per-marker names and missing markers
PER_MARKER = [("text", "cap.txt"), ("trc", "cap.trc"), ("c3d", "cap.c3d"), ("csv", "cap.csv")]


@pytest.mark.parametrize("rate", [15.0, 60.0])
@pytest.mark.parametrize(("fmt", "filename"), PER_MARKER)
def test_round_trip_by_extension(tmp_path, random_capture, assert_same, fmt, filename, rate):
    cap = random_capture(seed=int(rate), rate=rate)
    assert cap.missing.any() and not cap.missing.all()
    path = tmp_path / filename
    write_capture(cap, path)
    back = read_capture(path)
    assert_same(back, cap)
    assert back.units == "mm"
    assert back.source == str(path)
    assert back.start_time == pytest.approx(0.0, abs=1e-9)
    assert format_for(path).name == fmt


@pytest.mark.parametrize(("fmt", "filename"), PER_MARKER)
def test_round_trip_keeps_start_time(tmp_path, random_capture, assert_same, fmt, filename):
    cap = random_capture(seed=3, rate=60.0, start_time=2.5)  # 150 frames in: representable in C3D too
    path = tmp_path / filename
    write_capture(cap, path, format=fmt)
    back = read_capture(path, format=fmt)
    assert_same(back, cap)
    assert back.start_time == pytest.approx(2.5, abs=1e-9)


@pytest.mark.parametrize("rate", [15.0, 60.0])
def test_round_trip_landmarks_dialect(tmp_path, random_capture, assert_same, rate):
    cap = random_capture(seed=7, rate=rate, names=[f"L{i}" for i in range(20)])
    path = tmp_path / "track.csv"
    write_capture(cap, path, format="landmarks")
    header = path.read_text().splitlines()[0]
    assert header.startswith("frame,time_s,x0,y0,z0,x1,")
    back = read_capture(path)  # sniffed as the landmark dialect
    assert_same(back, cap)
    assert back.meta["csv_dialect"] == "landmarks"
    again = read_capture(path, format="landmarks")
    assert_same(again, cap)


@pytest.mark.parametrize("rate", [15.0, 60.0])
def test_round_trip_openface(tmp_path, random_capture, assert_same, rate):
    names = [f"OF{i}" for i in range(68)]
    cap = random_capture(seed=11, rate=rate, names=names, missing=0.2, whole_frames_only=True)
    assert cap.missing.any()
    path = tmp_path / "openface.csv"
    write_capture(cap, path, format="openface")
    assert path.read_text().startswith("frame, face_id, timestamp, confidence, success, X_0, X_1")
    back = read_capture(path)  # a .csv, sniffed as OpenFace
    assert_same(back, cap)
    assert back.units == "mm"
    np.testing.assert_array_equal(back.meta["confidence"] > 0, ~cap.missing.any(axis=1))


def test_text_round_trip_is_exact(tmp_path, random_capture):
    cap = random_capture(seed=5)
    path = tmp_path / "exact.txt"
    write_capture(cap, path)
    back = read_capture(path)
    np.testing.assert_array_equal(back.frames, cap.frames)
    assert "rate_assumed" not in back.meta


def test_csv_named_header_layout(tmp_path, random_capture):
    cap = random_capture(seed=2, names=["A", "b_c", "LIP:UP"])
    path = tmp_path / "named.csv"
    write_capture(cap, path)
    lines = path.read_text().splitlines()
    assert lines[0] == "frame,time,A_x,A_y,A_z,b_c_x,b_c_y,b_c_z,LIP:UP_x,LIP:UP_y,LIP:UP_z"
    missing_row = lines[1 + cap.n_frames // 2].split(",")
    assert missing_row[2:] == [""] * 9  # empty fields for a missing frame
    assert read_capture(path).names == ["A", "b_c", "LIP:UP"]


def test_trc_layout_follows_motion_analysis(tmp_path, random_capture):
    cap = random_capture(seed=4, names=["A", "B"], rate=60.0, n_frames=3, missing=0.0)
    cap.frames[1, 1] = np.nan
    path = tmp_path / "layout.trc"
    write_capture(cap, path)
    lines = path.read_text().split("\n")
    assert lines[0].split("\t")[:3] == ["PathFileType", "4", "(X/Y/Z)"]
    assert lines[1].split("\t") == [
        "DataRate",
        "CameraRate",
        "NumFrames",
        "NumMarkers",
        "Units",
        "OrigDataRate",
        "OrigDataStartFrame",
        "OrigNumFrames",
    ]
    assert lines[2].split("\t") == ["60.0", "60.0", "3", "2", "mm", "60.0", "1", "3"]
    assert lines[3] == "Frame#\tTime\tA\t\t\tB\t\t\t"
    assert lines[4] == "\t\tX1\tY1\tZ1\tX2\tY2\tZ2"
    assert lines[5] == ""
    row = lines[7].split("\t")
    assert row[:2] == ["2", "0.016667"]  # at most 6 decimals
    assert row[5:] == ["", "", "", ""]  # the missing last marker keeps its three fields: a tab ends every row
    assert all(len(f.partition(".")[2]) <= 6 for line in lines[6:] for f in line.split("\t"))


def test_formats_registry():
    assert {"text", "trc", "c3d", "csv", "landmarks", "openface"} <= set(FORMATS)
    assert FORMATS["text"].extensions == (".txt",)
    assert FORMATS["trc"].extensions == (".trc",)
    assert FORMATS["c3d"].extensions == (".c3d",)
    assert FORMATS["csv"].extensions == (".csv",)
    for f in FORMATS.values():
        assert callable(f.read) and f.module is not None


def test_format_for_by_name_and_extension(tmp_path):
    assert format_for("a.TRC").name == "trc"
    assert format_for("dir.d/a.c3d").name == "c3d"
    assert format_for("a.csv").name == "csv"
    assert format_for("a.dat", "text").name == "text"
    assert format_for("a.dat", "TRC").name == "trc"
    assert format_for("a.dat", ".c3d").name == "c3d"
    assert format_for("a.csv", "landmarks").name == "landmarks"
    with pytest.raises(CaptureError) as err:
        format_for("weird.xyz")
    msg = str(err.value)
    assert "weird.xyz" in msg and "'.xyz'" in msg
    for name in FORMATS:
        assert name in msg
    with pytest.raises(CaptureError, match="unknown format 'bvh'"):
        format_for("a.txt", "bvh")
    with pytest.raises(CaptureError, match="no extension"):
        format_for(tmp_path / "noext")


def test_explicit_format_overrides_extension(tmp_path, random_capture, assert_same):
    cap = random_capture(seed=9)
    path = tmp_path / "capture.dat"
    write_capture(cap, path, format="trc")
    assert path.read_text().startswith("PathFileType")
    assert_same(read_capture(path, format="trc"), cap)


@pytest.mark.parametrize("filename", ["big.txt", "big.trc", "big.csv", "big.c3d"])
def test_readers_are_fast(tmp_path, random_capture, filename):
    names = [f"MARKER_{i:02d}" for i in range(39)]
    cap = random_capture(seed=1, n_frames=2000, names=names, rate=60.0, missing=0.02)
    path = tmp_path / filename
    write_capture(cap, path)
    t0 = time.perf_counter()
    back = read_capture(path)
    elapsed = time.perf_counter() - t0
    assert back.n_frames == 2000 and back.n_markers == 39
    assert elapsed < 1.0, f"{filename}: {elapsed:.2f} s for 2000 frames x 39 markers"


def test_source_is_set_and_capture_is_plain(tmp_path, random_capture):
    cap = random_capture(seed=6)
    path = tmp_path / "s.txt"
    write_capture(cap, str(path))
    back = read_capture(str(path))
    assert isinstance(back, Capture)
    assert back.source == str(path)
    assert back.frames.dtype == np.float64
