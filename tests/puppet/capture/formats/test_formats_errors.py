"""Malformed capture files fail with a CaptureError that names the file and, where one applies, the line."""

from __future__ import annotations

import numpy as np
import pytest

from puppet.capture.capture import Capture, CaptureError
from puppet.capture.formats import read_capture, write_capture


def _fails(path, *, line: int | None, match: str | tuple[str, ...], format: str | None = None) -> CaptureError:
    """Reading ``path`` raises one line, ``PATH:LINE: cause`` (``PATH: cause`` without a line), holding ``match``."""
    with pytest.raises(CaptureError) as err:
        read_capture(path, format=format)
    exc = err.value
    msg = str(exc)
    assert msg.startswith(f"{path}:{line}: " if line is not None else f"{path}: "), msg
    assert "\n" not in msg, msg
    assert exc.path == str(path)
    assert exc.line == line, msg
    for part in (match,) if isinstance(match, str) else match:
        assert part in msg, msg
    return exc


def _small() -> Capture:
    frames = np.arange(4 * 3 * 3, dtype=float).reshape(4, 3, 3)
    return Capture(frames=frames, names=["A", "B", "C"], rate=15.0)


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


def _trc_head(keep: int) -> str:
    """The first ``keep`` lines of the TRC sample."""
    return "\n".join(_trc_text().split("\n")[:keep]) + "\n"


def _openface_text(rows: int = 2) -> str:
    cols = ["frame", "face_id", "timestamp", "confidence", "success", "gaze_0_x"]
    cols += [f"x_{i}" for i in range(68)] + [f"{a}_{i}" for a in "XYZ" for i in range(68)] + ["AU01_r"]
    lines = [", ".join(cols)]
    for r in range(rows):
        vals = [str(r + 1), "0", f"{r / 30:.3f}", "0.98", "1", "0.1"] + ["100"] * 68 + ["1.5"] * 204 + ["0.2"]
        lines.append(", ".join(vals))
    return "\n".join(lines) + "\n"


def case(id: str, name: str, content: str | bytes | None, line: int | None, match, format: str | None = None):
    """One malformed file: its name, its content (text, bytes, or None for no file at all), the line the error
    names (None: no line applies), what the message says (a fragment or a tuple of them), the format asked for."""
    return pytest.param(name, content, line, match, format, id=id)


MALFORMED = [
    # ------------------------------------------------------------ any format
    *[case(f"missing-file-.{ext}", f"nope.{ext}", None, None, "no such file") for ext in ("txt", "trc", "c3d", "csv", "xyz")],
    case("unknown-extension", "capture.bvh", "HIERARCHY\n", None, ("unknown capture format", "'.bvh'", "trc (.trc)")),
    case("unknown-format-name", "capture.txt", "1 2 3\n", None, "unknown format 'fbx'", format="fbx"),
    # ------------------------------------------------------------ text
    case("text-wrong-column-count", "bad.txt", "# names: A B\n# rate: 30\n1 2 3 4 5 6\n1 2 3 4 5\n", 4, "expected 6 numbers"),
    case("text-wrong-column-count-without-names", "bad.txt", "1 2 3 4 5 6\n\n1 2 3 4 5 6\n1 2 3\n", 4, "expected 6 numbers, got 3"),
    case("text-not-a-multiple-of-three", "bad.txt", "# a comment\n1 2 3 4\n", 2, "not a multiple of 3"),
    case("text-non-number", "bad.txt", "1 2 3\n4 five 6\n", 2, "not a number: 'five' (column 2)"),
    case("text-bad-rate", "bad.txt", "# rate: fast\n1 2 3\n", 1, "rate is not a number"),
    case("text-no-frames", "empty.txt", "# names: A B\n# rate: 15\n\n", None, "no frames"),
    case("text-not-utf8", "binary.txt", b"1 2 3\n\xff\xfe\x00\n", 2, "not a text file"),
    case("text-duplicate-names", "dup.txt", "# names: A A\n1 2 3 4 5 6\n", None, "duplicate marker names"),
    # ------------------------------------------------------------ TRC
    case("trc-too-few-values", "bad.trc", _trc_text() + "3\t0.067\t1\t2\t3\t4\t5\n", 9, "expected 8 fields"),
    case("trc-too-many-values", "bad.trc", _trc_text() + "3\t0.067\t1\t2\t3\t4\t5\t6\t7\n", 9, "expected 8 fields"),
    case(
        "trc-non-number",
        "bad.trc",
        _trc_text().replace("2\t0.033\t1\t2\t3\t4", "2\t0.033\t1\t2\t3\tx4"),
        8,
        "not a number: 'x4' (column 6)",
    ),
    *[case(f"trc-header-cut-off-after-line-{keep}", "cut.trc", _trc_head(keep), keep + 1, "header cut off") for keep in (1, 2, 3, 4)],
    case("trc-no-frames", "empty.trc", _trc_head(6), None, "no frames"),
    case("trc-not-a-trc", "other.trc", "hello\tworld\n", 1, "PathFileType"),
    case("trc-bad-rate", "rate.trc", _trc_text().replace("30\t30\t2", "abc\t30\t2"), 3, "DataRate is not a number"),
    # ------------------------------------------------------------ CSV
    case("csv-wrong-column-count", "bad.csv", "frame,time,A_x,A_y,A_z\n0,0.0,1,2,3\n1,0.1,1,2\n", 3, "expected 5 fields, got 4"),
    case(
        "csv-non-number",
        "bad.csv",
        "frame,time_s,x0,y0,z0\n0,0.0,1,2,3\n1,0.04,1,2,3\n2,0.08,1,oops,3\n",
        4,
        "not a number: 'oops' (column 4)",
    ),
    case("csv-no-frames", "empty.csv", "frame,time,A_x,A_y,A_z\n", None, "no frames"),
    case("csv-empty-file", "nothing.csv", "", 1, "empty file"),
    case("csv-unrecognised-header", "odd.csv", "frame,time,A_x,A_y,B_z\n0,0,1,2,3\n", 1, "unrecognised CSV header at column 3"),
    case("csv-header-not-triplets", "odd.csv", "frame,A_x,A_y\n0,1,2\n", 1, "not a multiple of 3"),
    case("csv-landmarks-out-of-order", "lm.csv", "frame,time_s,x0,y0,z0,x2,y2,z2\n0,0,1,2,3,4,5,6\n", 1, "landmark columns out of order"),
    case("csv-dialect-mismatch", "named.csv", "frame,time,A_x,A_y,A_z\n0,0.0,1,2,3\n", 1, "not a landmarks CSV", format="landmarks"),
    # ------------------------------------------------------------ OpenFace
    case("openface-wrong-column-count", "of.csv", _openface_text() + "3, 0, 0.067, 0.9, 1\n", 4, "expected 279 fields, got 5"),
    case("openface-non-number", "of.csv", _openface_text().replace("1.5", "-nan(ind)", 1), 2, "not a number: '-nan(ind)'"),
    case("openface-no-frames", "of.csv", _openface_text(rows=0), None, "no frames"),
    case("openface-lacks-landmarks", "of.csv", _openface_text().replace(", Z_67", ", Q_67"), 1, "lacks 3D landmark columns: Z_67"),
    # ------------------------------------------------------------ C3D
    case("c3d-not-a-c3d", "text.c3d", b"PathFileType\t4\t(X/Y/Z)\n" * 100, None, "not a C3D file"),
]  # fmt: skip


@pytest.mark.parametrize(("name", "content", "line", "match", "format"), MALFORMED)
def test_malformed_file_is_a_one_line_error(tmp_path, name, content, line, match, format):
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    _fails(path, line=line, match=match, format=format)


@pytest.mark.parametrize(
    ("name", "content"), [("good.trc", _trc_text()), ("of.csv", _openface_text())], ids=["trc", "openface"]
)
def test_the_samples_the_malformed_files_start_from_read(tmp_path, name, content):
    path = tmp_path / name
    path.write_text(content)
    cap = read_capture(path)
    assert cap.n_frames == 2
    if name.endswith(".trc"):
        assert cap.names == ["A", "B"] and cap.rate == 30.0
    else:
        assert cap.n_markers == 68


def test_directory_is_not_a_capture(tmp_path):
    path = tmp_path / "dir.trc"
    path.mkdir()
    _fails(path, line=None, match="directory")


def test_write_unknown_extension(tmp_path):
    with pytest.raises(CaptureError, match="unknown capture format"):
        write_capture(_small(), tmp_path / "out.fbx")


# ---------------------------------------------------------------- C3D, cut from a written file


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


def test_c3d_truncated_data_reads_the_frames_it_holds(tmp_path):
    # the data present wins over the header's frame count, and a warning says so
    data = _written_c3d(tmp_path)
    path = tmp_path / "cut.c3d"
    data_start = len(data) - 512  # 4 frames x 3 points x 16 bytes fit in the last block
    path.write_bytes(data[: data_start + 2 * 3 * 16 + 5])
    cap = read_capture(path)
    assert cap.n_frames == 2 and cap.n_markers == 3
    np.testing.assert_allclose(cap.frames, _small().frames[:2], atol=1e-4, equal_nan=True)
    assert any("4 frames, the file holds 2" in w for w in cap.meta["warnings"])


def test_c3d_garbage_parameters_fall_back_to_the_header(tmp_path):
    data = bytearray(_written_c3d(tmp_path))
    data[512 + 4 : 1024] = bytes(range(256)) * 2  # scramble the parameter section (4 bytes longer: all shifts)
    path = tmp_path / "scrambled.c3d"
    path.write_bytes(bytes(data))
    try:
        cap = read_capture(path)
    except CaptureError as err:  # a one-line error naming the file is as good
        assert str(err).startswith(f"{path}") and "\n" not in str(err)
    else:  # the header's counts and rate still read its frames; the lost names are said to be lost
        assert cap.n_frames == 4 and cap.n_markers == 3 and cap.meta["c3d_reader"] == "header"
        assert any("POINT:USED" in w for w in cap.meta["warnings"])
    # the parameters scrambled in place (the data where it was): the points read right from the header
    data = bytearray(_written_c3d(tmp_path))
    data[512 + 4 : 1024] = (bytes(range(256)) * 2)[:508]
    path.write_bytes(bytes(data))
    cap = read_capture(path)
    np.testing.assert_allclose(cap.frames, _small().frames, atol=1e-4, equal_nan=True)
