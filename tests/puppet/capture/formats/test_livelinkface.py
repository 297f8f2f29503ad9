"""Live Link Face and plain ARKit weight CSVs read as WeightCaptures, write back, and fail as one-line errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from puppet.capture.arkit import APPLE_NAMES, ARKIT_NAMES
from puppet.capture.capture import Capture, CaptureError
from puppet.capture.formats import FORMATS, read_capture, write_capture
from puppet.capture.formats import livelinkface as llf
from puppet.capture.weights import WeightCapture
from puppet.resources import data_path

ARKIT_CAPTURES = Path(__file__).resolve().parents[4].parent / "shared" / "data" / "arkit-captures"
"""The real recordings beside the checkout (``shared/data``, as in ``tests/shared_data.py``); skipped if absent."""
HEADER = ["Timecode", "BlendshapeCount", *ARKIT_NAMES, *llf.HEAD_COLUMNS, *llf.EYE_COLUMNS]


def _llf_text(rows: int = 3, count: str = "BlendshapeCount") -> str:
    """A small Live Link Face file, a frame every 60 fps timecode frame from 10:00:00:58."""
    lines = [",".join(h if h != "BlendshapeCount" else count for h in HEADER)]
    for r in range(rows):
        f = 58 + r
        tc = f"10:00:{f // 60:02d}:{f % 60:02d}.000"
        values = [f"{(r + k) % 10 / 10:.4f}" for k in range(52)] + ["0.1", "-0.2", "0.05"] + ["0.01"] * 6
        lines.append(",".join([tc, "61", *values]))
    return "\n".join(lines) + "\n"


def _weights(seed: int = 0, n: int = 90, rate: float = 60.0, names=ARKIT_NAMES, rotations: bool = True):
    rng = np.random.default_rng(seed)
    return WeightCapture(
        weights=rng.random((n, len(names))),
        names=list(names),
        rate=rate,
        head=rng.uniform(-0.4, 0.4, (n, 3)) if rotations else None,
        eyes=rng.uniform(-0.5, 0.5, (n, 6)) if rotations else None,
    )


# ---------------------------------------------------------------- the real recordings


def _check_real(cap, frames: int, rate: float, measured: float) -> None:
    assert isinstance(cap, WeightCapture)
    assert cap.n_frames == frames
    assert cap.rate == rate
    assert cap.meta["timecode_rate"] == 60 and cap.meta["blendshape_count"] == 61
    assert cap.meta["measured_rate"] == pytest.approx(measured, abs=0.01)
    assert cap.names == list(ARKIT_NAMES)
    assert cap.times[0] == 0.0 and np.all(np.diff(cap.times) > 0)
    assert cap.times[-1] == pytest.approx((frames - 1) / measured, rel=1e-4)
    assert np.isfinite(cap.weights).all()
    assert cap.eyes is not None and cap.eyes.shape == (frames, 6)
    assert np.abs(cap.eyes).max() < 1.0  # radians (a degree file would reach tens)


def test_shipped_recording():
    path = data_path("livelinkface_sentien.csv")
    cap = read_capture(path)
    _check_real(cap, 1628, 60.0, 59.904)
    assert cap.source == str(path)
    assert cap.meta["timecode_start"] == "11:25:20:22.440"
    assert cap.weights.min() >= 0.0 and cap.weights.max() <= 1.0
    assert cap.head is not None and cap.head.shape == (1628, 3)
    assert 0.1 < np.abs(cap.head).max() < 0.5  # yaw/pitch/roll in radians, some head motion
    assert cap.column("JawOpen").max() > 0.3


@pytest.mark.skipif(not ARKIT_CAPTURES.is_dir(), reason="shared/data/arkit-captures is absent")
def test_real_recordings_beside_the_checkout():
    sentien = read_capture(ARKIT_CAPTURES / "livelinkface_sentien_recording.csv")
    _check_real(sentien, 1628, 60.0, 59.904)
    assert sentien.weights.min() >= 0.0 and sentien.weights.max() <= 1.0
    assert sentien.head is not None and np.abs(sentien.head).max() > 0.1

    # Alex's range-of-motion take: 30 fps on a 60 fps timecode (FF steps by 2), BlendShapeCount spelled with a
    # capital S, head rotation switched off in the app (all zeros: read as None), weights overshooting 1 a little
    alex = read_capture(ARKIT_CAPTURES / "livelinkface_alex_rom_3.csv")
    _check_real(alex, 4030, 30.0, 29.982)
    assert alex.head is None and alex.meta["head_untracked"]
    assert alex.weights.min() >= 0.0 and 1.0 <= alex.weights.max() <= 1.01


# ---------------------------------------------------------------- round trips


@pytest.mark.parametrize("rate", [60.0, 30.0, 24.0, 25.0, 120.0])
def test_round_trip(tmp_path, rate):
    cap = _weights(seed=int(rate), rate=rate)
    cap.weights[5, 3] = np.nan  # missing values stay missing
    path = tmp_path / "take.csv"
    write_capture(cap, path)
    back = read_capture(path)
    assert isinstance(back, WeightCapture)
    assert back.names == list(ARKIT_NAMES)
    assert back.rate == rate
    np.testing.assert_allclose(back.weights, cap.weights, atol=1e-4, equal_nan=True)
    np.testing.assert_allclose(back.times, cap.times, atol=1e-4)
    np.testing.assert_allclose(back.head, cap.head, atol=1e-4)
    np.testing.assert_allclose(back.eyes, cap.eyes, atol=1e-4)


def test_written_layout(tmp_path):
    cap = _weights(n=3, rotations=False)
    path = tmp_path / "take.csv"
    write_capture(cap, path, format="livelinkface")
    lines = path.read_text().splitlines()
    assert lines[0].split(",") == HEADER
    assert lines[1].startswith("00:00:00:00.000,61,") and lines[2].startswith("00:00:00:01.000,61,")
    for line in lines[1:]:
        fields = line.split(",")
        assert len(fields) == 63
        assert all(len(f.partition(".")[2]) <= 6 for f in fields[1:])
        assert fields[-9:] == ["0.000000"] * 9  # no head or eyes: zeros
    back = read_capture(path)
    assert back.head is None and back.eyes is None


def test_shipped_recording_round_trips(tmp_path):
    cap = read_capture(data_path("livelinkface_sentien.csv"))
    path = tmp_path / "copy.csv"
    write_capture(cap, path)
    assert path.read_text().splitlines()[1].startswith("11:25:20:22.440,61,0.000001,0.174303,")
    back = read_capture(path)
    assert back.rate == cap.rate and back.meta["timecode_start"] == cap.meta["timecode_start"]
    for a in ("weights", "times", "head", "eyes"):
        np.testing.assert_allclose(getattr(back, a), getattr(cap, a), atol=1e-4)


def test_partial_and_rig_named_captures_write_all_52(tmp_path):
    part = WeightCapture(weights=[[0.5, 0.25]], names=["jawOpen", "eyeBlink_L"], rate=60)
    path = tmp_path / "part.csv"
    write_capture(part, path)
    back = read_capture(path)
    assert back.column("JawOpen")[0] == 0.5 and back.column("EyeBlinkLeft")[0] == 0.25
    assert np.count_nonzero(back.weights) == 2

    rig = WeightCapture(
        weights=[[0.2, 0.6, 0.9, 1.0]],
        names=["browInnerUp_L", "browInnerUp_R", "mouthSmile_R", "cheekRaiser_L"],
        rate=60,
    )
    write_capture(rig, path)
    back = read_capture(path)
    assert back.column("BrowInnerUp")[0] == pytest.approx(0.4)
    assert back.column("MouthSmileRight")[0] == pytest.approx(0.9)
    assert np.count_nonzero(back.weights) == 2


def test_short_take_and_midnight(tmp_path):
    path = tmp_path / "short.csv"
    path.write_text(_llf_text(rows=3))  # 10:00:00:58 .. 10:00:01:00
    cap = read_capture(path)
    assert cap.rate == 60.0
    np.testing.assert_allclose(cap.times, [0, 1 / 60, 2 / 60])
    path.write_text(_llf_text(rows=3).replace("10:00:00:", "23:59:59:").replace("10:00:01:", "00:00:00:"))
    np.testing.assert_allclose(read_capture(path).times, [0, 1 / 60, 2 / 60])
    path.write_text(_llf_text(rows=1))
    one = read_capture(path)
    assert one.n_frames == 1 and one.rate == 60.0 and one.meta["rate_assumed"]


def test_count_column_either_spelling(tmp_path):
    path = tmp_path / "caps.csv"
    path.write_text(_llf_text(count="BlendShapeCount"))
    assert read_capture(path).n_frames == 3


def test_nan_and_inf_weights_are_missing(tmp_path):
    text = _llf_text().splitlines()
    row = text[2].split(",")
    row[2], row[3], row[4], row[54] = "nan", "inf", "", "-inf"
    text[2] = ",".join(row)
    path = tmp_path / "holes.csv"
    path.write_text("\n".join(text) + "\n")
    cap = read_capture(path)
    assert np.isnan(cap.weights[1, :3]).all() and np.isfinite(cap.weights[1, 3:]).all()
    assert np.isnan(cap.head[1, 0]) and np.isfinite(cap.weights[[0, 2]]).all()


# ---------------------------------------------------------------- plain ARKit weight CSVs


def test_plain_csv_with_lower_camel_names_and_a_time_column(tmp_path):
    names = ["eyeBlinkLeft", "jawOpen", "mouthSmile_R", "browInnerUp"]
    lines = ["frame,time," + ",".join(names)]
    for i in range(10):
        lines.append(f"{i},{1.5 + i / 30:.5f},{i / 10},{1 - i / 10},0.5,0.25")
    path = tmp_path / "arkit.csv"
    path.write_text("\n".join(lines) + "\n")
    cap = read_capture(path)
    assert isinstance(cap, WeightCapture)
    assert cap.names == names  # as the file spells them
    assert cap.rate == 30.0 and cap.meta["format"] == "arkit-csv"
    np.testing.assert_allclose(cap.times, np.arange(10) / 30, atol=1e-4)
    np.testing.assert_allclose(cap.column("jawOpen"), 1 - np.arange(10) / 10)
    assert cap.head is None and cap.eyes is None


def test_plain_csv_without_time_and_every_apple_name(tmp_path):
    path = tmp_path / "arkit.csv"
    path.write_text(",".join(APPLE_NAMES) + "\n" + ",".join(["0.5"] * 52) + "\n" + ",".join(["0.25"] * 52) + "\n")
    cap = read_capture(path)
    assert cap.names == list(APPLE_NAMES) and cap.rate == 60.0 and cap.meta["rate_assumed"]
    assert llf.read(path, rate=24).rate == 24.0
    assert read_capture(path, format="livelinkface").n_frames == 2


def test_formats_table_and_marker_files_still_sniff(tmp_path):
    assert FORMATS["livelinkface"].module is llf and FORMATS["livelinkface"].write is not None
    path = tmp_path / "markers.csv"
    path.write_text("frame,time,JawOpen_x,JawOpen_y,JawOpen_z\n0,0.0,1,2,3\n")
    assert isinstance(read_capture(path), Capture)


def test_writing_the_wrong_kind_of_capture(tmp_path):
    markers = Capture(frames=np.zeros((2, 1, 3)), names=["A"], rate=15)
    with pytest.raises(CaptureError, match="marker capture"):
        write_capture(markers, tmp_path / "m.csv", format="livelinkface")
    with pytest.raises(CaptureError, match="holds marker positions, not blendshape weights"):
        write_capture(_weights(n=2), tmp_path / "w.trc")
    with pytest.raises(CaptureError, match="no ARKit blendshape weights"):
        write_capture(WeightCapture(weights=[[1.0]], names=["smile"], rate=60), tmp_path / "w.csv")


# ---------------------------------------------------------------- malformed files


def _bad_row(text: str, line: int, column: int, value: str) -> str:
    """The text with the field at ``column`` (0-based) of line ``line`` (1-based) replaced."""
    lines = text.splitlines()
    fields = lines[line - 1].split(",")
    fields[column] = value
    lines[line - 1] = ",".join(fields)
    return "\n".join(lines) + "\n"


def case(
    id: str, content: str | bytes, line: int | None, match, format: str | None = None, name: str = "face.csv"
):
    return pytest.param(name, content, line, match, format, id=id)


_GOOD = _llf_text()
MALFORMED = [
    case("empty-file", "", 1, "empty file"),
    case("blank-header", "\n\n", 1, "empty file", format="livelinkface"),
    case("header-only", ",".join(HEADER) + "\n", None, "no frames"),
    case("too-few-fields", _GOOD + "10:00:01:01.000,61,0.5\n", 5, "expected 63 fields, got 3"),
    case("too-many-fields", _GOOD.replace("\n10:00:00:59.000,61,", "\n10:00:00:59.000,61,0.5,", 1), 3, "expected 63 fields, got 64"),
    case("not-a-number", _bad_row(_GOOD, 2, 7, "0.5x"), 2, "not a number: '0.5x' (column 8)"),
    case("not-a-number-in-count", _bad_row(_GOOD, 3, 1, "sixty-one"), 3, "not a number: 'sixty-one' (column 2)"),
    case("bad-timecode", _bad_row(_GOOD, 3, 0, "10:00:01"), 3, ("bad timecode '10:00:01' (column 1)", "HH:MM:SS:FF.fff")),
    case("bad-timecode-minutes", _bad_row(_GOOD, 2, 0, "10:61:00:00.000"), 2, "bad timecode '10:61:00:00.000'"),
    case("bad-timecode-text", _bad_row(_GOOD, 2, 0, "noon"), 2, "bad timecode 'noon'"),
    case("no-arkit-names", "frame,time\n0,0.0\n", 1, "no ARKit blendshape columns", format="livelinkface"),
    case("marker-header-as-arkit", "frame,time,A_x,A_y,A_z\n0,0,1,2,3\n", 1, "column 3 'A_x' is not an ARKit blendshape", format="livelinkface"),
    case("unknown-column", "JawOpen,EyeBlinkLeft,Bogus\n0,0,0\n", 1, "column 3 'Bogus' is not an ARKit blendshape"),
    case("duplicate-name", "JawOpen,EyeBlinkLeft,jawOpen\n0,0,0\n", 1, "columns 1 and 3 are both JawOpen"),
    case("half-a-head", "Timecode,JawOpen,HeadYaw\n00:00:00:00.000,0,0\n", 1, "has HeadYaw but not HeadPitch, HeadRoll"),
    case("not-utf8", b"JawOpen\n0.5\n\xff\xfe\n", 3, "not a text file"),
    case("wrong-dialect", _GOOD, 1, "not a landmarks CSV", format="landmarks"),
]  # fmt: skip


@pytest.mark.parametrize(("name", "content", "line", "match", "format"), MALFORMED)
def test_malformed_file_is_a_one_line_error(tmp_path, name, content, line, match, format):
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    with pytest.raises(CaptureError) as err:
        read_capture(path, format=format)
    exc = err.value
    msg = str(exc)
    assert msg.startswith(f"{path}:{line}: " if line is not None else f"{path}: "), msg
    assert "\n" not in msg, msg
    assert exc.path == str(path) and exc.line == line, msg
    for part in (match,) if isinstance(match, str) else match:
        assert part in msg, msg


def test_the_sample_the_malformed_files_start_from_reads(tmp_path):
    path = tmp_path / "face.csv"
    path.write_text(_GOOD)
    cap = read_capture(path)
    assert cap.n_frames == 3 and cap.head is not None and cap.eyes is not None
