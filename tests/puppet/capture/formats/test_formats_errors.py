"""Malformed capture files fail with a CaptureError that names the file and, where one applies, the line."""

from __future__ import annotations

import numpy as np
import pytest

from puppet.capture.capture import Capture, CaptureError
from puppet.capture.formats import read_capture, write_capture


def _fails(path, *, line: int | None, match: str, format: str | None = None) -> CaptureError:
    with pytest.raises(CaptureError) as err:
        read_capture(path, format=format)
    exc = err.value
    msg = str(exc)
    assert path.name in msg
    assert exc.path == str(path)
    if line is not None:
        assert f"{path.name}:{line}:" in msg
        assert exc.line == line
    assert match in msg, msg
    return exc


def _small() -> Capture:
    frames = np.arange(4 * 3 * 3, dtype=float).reshape(4, 3, 3)
    return Capture(frames=frames, names=["A", "B", "C"], rate=15.0)


# ---------------------------------------------------------------- any format


def test_missing_file(tmp_path):
    for name in ("nope.txt", "nope.trc", "nope.c3d", "nope.csv", "nope.xyz"):
        _fails(tmp_path / name, line=None, match="no such file")


def test_unknown_extension(tmp_path):
    path = tmp_path / "capture.bvh"
    path.write_text("HIERARCHY\n")
    exc = _fails(path, line=None, match="unknown capture format")
    assert "'.bvh'" in str(exc) and "trc (.trc)" in str(exc)


def test_unknown_format_name(tmp_path):
    path = tmp_path / "capture.txt"
    path.write_text("1 2 3\n")
    _fails(path, line=None, match="unknown format 'fbx'", format="fbx")


def test_directory_is_not_a_capture(tmp_path):
    path = tmp_path / "dir.trc"
    path.mkdir()
    _fails(path, line=None, match="directory")


def test_write_unknown_extension(tmp_path):
    with pytest.raises(CaptureError, match="unknown capture format"):
        write_capture(_small(), tmp_path / "out.fbx")


# ---------------------------------------------------------------- text


def test_text_wrong_column_count(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("# names: A B\n# rate: 30\n1 2 3 4 5 6\n1 2 3 4 5\n")
    _fails(path, line=4, match="expected 6 numbers")


def test_text_wrong_column_count_without_names(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("1 2 3 4 5 6\n\n1 2 3 4 5 6\n1 2 3\n")
    _fails(path, line=4, match="expected 6 numbers, got 3")


def test_text_not_a_multiple_of_three(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("# a comment\n1 2 3 4\n")
    _fails(path, line=2, match="not a multiple of 3")


def test_text_non_number(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("1 2 3\n4 five 6\n")
    _fails(path, line=2, match="not a number: 'five' (column 2)")


def test_text_bad_rate(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("# rate: fast\n1 2 3\n")
    _fails(path, line=1, match="rate is not a number")


def test_text_no_frames(tmp_path):
    path = tmp_path / "empty.txt"
    path.write_text("# names: A B\n# rate: 15\n\n")
    _fails(path, line=None, match="no frames")


def test_text_not_utf8(tmp_path):
    path = tmp_path / "binary.txt"
    path.write_bytes(b"1 2 3\n\xff\xfe\x00\n")
    _fails(path, line=2, match="not a text file")


def test_text_duplicate_names(tmp_path):
    path = tmp_path / "dup.txt"
    path.write_text("# names: A A\n1 2 3 4 5 6\n")
    _fails(path, line=None, match="duplicate marker names")


# ---------------------------------------------------------------- TRC


def _trc_text() -> str:
    return (
        "PathFileType\t4\t(X/Y/Z)\tbad.trc\n"
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
        "30\t30\t2\t2\tmm\t30\t1\t2\n"
        "Frame#\tTime\tA\t\t\tB\t\t\t\n"
        "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n"
        "\n"
        "1\t0.000\t1\t2\t3\t4\t5\t6\n"
        "2\t0.033\t1\t2\t3\t4\t5\t6\n"
    )


def test_trc_sample_reads(tmp_path):
    path = tmp_path / "good.trc"
    path.write_text(_trc_text())
    cap = read_capture(path)
    assert cap.names == ["A", "B"] and cap.n_frames == 2 and cap.rate == 30.0


def test_trc_wrong_column_count(tmp_path):
    path = tmp_path / "bad.trc"
    path.write_text(_trc_text() + "3\t0.067\t1\t2\t3\t4\t5\n")
    _fails(path, line=9, match="expected 8 fields")


def test_trc_too_many_values(tmp_path):
    path = tmp_path / "bad.trc"
    path.write_text(_trc_text() + "3\t0.067\t1\t2\t3\t4\t5\t6\t7\n")
    _fails(path, line=9, match="expected 8 fields")


def test_trc_non_number(tmp_path):
    path = tmp_path / "bad.trc"
    path.write_text(_trc_text().replace("2\t0.033\t1\t2\t3\t4", "2\t0.033\t1\t2\t3\tx4"))
    _fails(path, line=8, match="not a number: 'x4' (column 6)")


@pytest.mark.parametrize(("keep", "line"), [(1, 2), (2, 3), (3, 4), (4, 5)])
def test_trc_header_cut_off(tmp_path, keep, line):
    path = tmp_path / "cut.trc"
    path.write_text("\n".join(_trc_text().split("\n")[:keep]) + "\n")
    _fails(path, line=line, match="header cut off")


def test_trc_no_frames(tmp_path):
    path = tmp_path / "empty.trc"
    path.write_text("\n".join(_trc_text().split("\n")[:6]) + "\n")
    _fails(path, line=None, match="no frames")


def test_trc_not_a_trc(tmp_path):
    path = tmp_path / "other.trc"
    path.write_text("hello\tworld\n")
    _fails(path, line=1, match="PathFileType")


def test_trc_bad_rate(tmp_path):
    path = tmp_path / "rate.trc"
    path.write_text(_trc_text().replace("30\t30\t2", "abc\t30\t2"))
    _fails(path, line=3, match="DataRate is not a number")


# ---------------------------------------------------------------- CSV


def test_csv_wrong_column_count(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("frame,time,A_x,A_y,A_z\n0,0.0,1,2,3\n1,0.1,1,2\n")
    _fails(path, line=3, match="expected 5 fields, got 4")


def test_csv_non_number(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("frame,time_s,x0,y0,z0\n0,0.0,1,2,3\n1,0.04,1,2,3\n2,0.08,1,oops,3\n")
    _fails(path, line=4, match="not a number: 'oops' (column 4)")


def test_csv_no_frames(tmp_path):
    path = tmp_path / "empty.csv"
    path.write_text("frame,time,A_x,A_y,A_z\n")
    _fails(path, line=None, match="no frames")


def test_csv_empty_file(tmp_path):
    path = tmp_path / "nothing.csv"
    path.write_text("")
    _fails(path, line=1, match="empty file")


def test_csv_unrecognised_header(tmp_path):
    path = tmp_path / "odd.csv"
    path.write_text("frame,time,A_x,A_y,B_z\n0,0,1,2,3\n")
    _fails(path, line=1, match="unrecognised CSV header at column 3")


def test_csv_header_not_triplets(tmp_path):
    path = tmp_path / "odd.csv"
    path.write_text("frame,A_x,A_y\n0,1,2\n")
    _fails(path, line=1, match="not a multiple of 3")


def test_csv_landmarks_out_of_order(tmp_path):
    path = tmp_path / "lm.csv"
    path.write_text("frame,time_s,x0,y0,z0,x2,y2,z2\n0,0,1,2,3,4,5,6\n")
    _fails(path, line=1, match="landmark columns out of order")


def test_csv_dialect_mismatch(tmp_path):
    path = tmp_path / "named.csv"
    path.write_text("frame,time,A_x,A_y,A_z\n0,0.0,1,2,3\n")
    _fails(path, line=1, match="not a landmarks CSV", format="landmarks")


# ---------------------------------------------------------------- OpenFace


def _openface_text(rows: int = 2) -> str:
    cols = ["frame", "face_id", "timestamp", "confidence", "success", "gaze_0_x"]
    cols += [f"x_{i}" for i in range(68)] + [f"{a}_{i}" for a in "XYZ" for i in range(68)] + ["AU01_r"]
    lines = [", ".join(cols)]
    for r in range(rows):
        vals = [str(r + 1), "0", f"{r / 30:.3f}", "0.98", "1", "0.1"] + ["100"] * 68 + ["1.5"] * 204 + ["0.2"]
        lines.append(", ".join(vals))
    return "\n".join(lines) + "\n"


def test_openface_wrong_column_count(tmp_path):
    path = tmp_path / "of.csv"
    path.write_text(_openface_text() + "3, 0, 0.067, 0.9, 1\n")
    _fails(path, line=4, match="expected 279 fields, got 5")


def test_openface_non_number(tmp_path):
    path = tmp_path / "of.csv"
    path.write_text(_openface_text().replace("1.5", "-nan(ind)", 1))
    _fails(path, line=2, match="not a number: '-nan(ind)'")


def test_openface_no_frames(tmp_path):
    path = tmp_path / "of.csv"
    path.write_text(_openface_text(rows=0))
    _fails(path, line=None, match="no frames")


def test_openface_lacks_landmarks(tmp_path):
    path = tmp_path / "of.csv"
    path.write_text(_openface_text().replace(", Z_67", ", Q_67"))
    _fails(path, line=1, match="lacks 3D landmark columns: Z_67")


# ---------------------------------------------------------------- C3D


def _written_c3d(tmp_path) -> bytes:
    path = tmp_path / "good.c3d"
    write_capture(_small(), path)
    return path.read_bytes()


@pytest.mark.parametrize("keep", [0, 10, 300, 600, 1100])
def test_c3d_truncated_header_or_parameters(tmp_path, keep):
    data = _written_c3d(tmp_path)
    path = tmp_path / "cut.c3d"
    path.write_bytes(data[:keep])
    _fails(path, line=None, match="C3D")


def test_c3d_truncated_data(tmp_path):
    data = _written_c3d(tmp_path)
    path = tmp_path / "cut.c3d"
    data_start = len(data) - 512  # 4 frames x 3 points x 16 bytes fit in the last block
    path.write_bytes(data[: data_start + 2 * 3 * 16 + 5])
    _fails(path, line=None, match="truncated C3D file: 2 of 4 frames")


def test_c3d_not_a_c3d(tmp_path):
    path = tmp_path / "text.c3d"
    path.write_bytes(b"PathFileType\t4\t(X/Y/Z)\n" * 100)
    _fails(path, line=None, match="corrupt or truncated C3D")


def test_c3d_garbage_parameters(tmp_path):
    data = bytearray(_written_c3d(tmp_path))
    data[512 + 4 : 1024] = bytes(range(256)) * 2  # scramble the parameter section after its header
    path = tmp_path / "scrambled.c3d"
    path.write_bytes(bytes(data))
    with pytest.raises(CaptureError) as err:
        read_capture(path)
    assert "scrambled.c3d" in str(err.value)
