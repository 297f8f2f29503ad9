"""The chunked TRC and text readers: any chunk size reads the same capture as one whole read, and an error in a
later chunk still names its own line."""

from __future__ import annotations

import numpy as np
import pytest

from puppet.capture.capture import Capture, CaptureError
from puppet.capture.formats import read_capture, text, trc
from puppet.capture.formats.text import RowBuffer, iter_lines, read_text

# the dialect samples: Cortex (CRLF, trailing tabs, nan and empty fields, a NumFrames that disagrees) and
# OpenSim (double tabs in the header, a missing last marker)
from tests.puppet.capture.formats.test_formats_dialects import OPENSIM_TRC, TRC_CORTEX

TRICKY = [
    "a\r\nb\r\n\r\nc",
    "a\rb\r\rc\r",
    "a\nb\n\n",
    "\ufeffhead\tline\r\nx\x0cy\u2028z\x85w\n",
    "one line, no break",
    "\r",
    "\r\n\r\n",
    "",
]


@pytest.mark.parametrize("content", TRICKY, ids=range(len(TRICKY)))
def test_lines_are_those_of_the_whole_text_at_every_chunk_size(tmp_path, content):
    path = tmp_path / "t.txt"
    path.write_bytes(content.encode("utf-8"))
    want = read_text(path).splitlines()
    for chunk in range(1, len(content) + 3):
        assert list(iter_lines(path, chunk)) == want, chunk


def _same(a: Capture, b: Capture) -> None:
    assert a.names == b.names and a.rate == b.rate and a.units == b.units and a.start_time == b.start_time
    np.testing.assert_array_equal(a.frames, b.frames)  # NaN where the other has NaN, bit for bit elsewhere
    assert a.frames.dtype == np.float64 and a.frames.flags.c_contiguous
    np.testing.assert_array_equal(a.meta["frame_numbers"], b.meta["frame_numbers"])
    assert a.meta.get("warnings") == b.meta.get("warnings")


def _written(tmp_path, n_frames: int = 120, name: str = "ours.trc"):
    rng = np.random.default_rng(3)
    frames = rng.normal(0.0, 50.0, (n_frames, 5, 3))
    frames[n_frames // 3, 2] = np.nan
    frames[n_frames - 1, 4] = np.nan  # the last field of the last row empty
    frames[n_frames // 2] = np.nan  # a frame with nothing
    path = tmp_path / name
    trc.write(Capture(frames, ["A", "B", "C", "D", "E"], rate=60.0), path)
    return path


@pytest.mark.parametrize("sample", ["cortex", "opensim", "ours"])
@pytest.mark.parametrize("chunk", [1, 2, 3, 7, 64, 1000])
def test_any_chunk_size_reads_the_same_capture(tmp_path, sample, chunk):
    if sample == "ours":
        path = _written(tmp_path)
    else:
        path = tmp_path / f"{sample}.trc"
        path.write_bytes((TRC_CORTEX if sample == "cortex" else OPENSIM_TRC).encode())
    _same(trc.read(path, chunk_chars=chunk), trc.read(path))


def _lines_of(path) -> list[str]:
    return path.read_text().split("\n")


@pytest.mark.parametrize("chunk", [5, 97, 256, 4096])
def test_a_bad_number_in_a_later_chunk_names_its_line(tmp_path, chunk):
    path = _written(tmp_path)
    lines = _lines_of(path)
    lines[100] = lines[100].replace("\t", "\t1.5x", 1)  # line 101's Time field
    path.write_text("\n".join(lines))
    with pytest.raises(CaptureError) as err:
        trc.read(path, chunk_chars=chunk)
    assert err.value.line == 101 and "not a number: '1.5x" in str(err.value)
    assert str(err.value).startswith(f"{path}:101: ")


@pytest.mark.parametrize("chunk", [5, 256, 4096])
def test_a_short_or_long_row_in_a_later_chunk_names_its_line(tmp_path, chunk):
    path = _written(tmp_path)
    lines = _lines_of(path)
    short = list(lines)
    short[90] = "\t".join(short[90].split("\t")[:9])
    path.write_text("\n".join(short))
    with pytest.raises(CaptureError, match="expected 17 fields") as err:
        trc.read(path, chunk_chars=chunk)
    assert err.value.line == 91
    long = list(lines)
    long[-2] += "\t\t9.5"  # the last row (no line end after it)
    path.write_text("\n".join(long[:-1]))
    with pytest.raises(CaptureError, match="got more") as err:
        trc.read(path, chunk_chars=chunk)
    assert err.value.line == len(lines) - 1


def test_a_bad_byte_in_a_later_chunk_names_its_line(tmp_path):
    path = _written(tmp_path)
    data = path.read_bytes().split(b"\n")
    data[80] = data[80][:10] + b"\xff" + data[80][10:]
    path.write_bytes(b"\n".join(data))
    for chunk in (3, 300, 1 << 20):
        with pytest.raises(CaptureError, match="invalid UTF-8") as err:
            trc.read(path, chunk_chars=chunk)
        assert err.value.line == 81


def test_a_byte_order_mark_and_crlf_across_chunks(tmp_path):
    path = _written(tmp_path)
    body = path.read_text().replace("\n", "\r\n")
    path.write_bytes(b"\xef\xbb\xbf" + body.encode())
    plain = trc.read(_written(tmp_path, name="plain.trc"))
    for chunk in (1, 2, 13, 1 << 20):
        _same(trc.read(path, chunk_chars=chunk), plain)


@pytest.mark.parametrize("declared", ["1", "5", "119", "120", "121", "100000"])
def test_a_numframes_that_is_wrong_neither_loses_nor_adds_frames(tmp_path, declared):
    path = _written(tmp_path)
    lines = _lines_of(path)
    values = lines[2].split("\t")
    values[2] = values[7] = declared
    lines[2] = "\t".join(values)
    path.write_text("\n".join(lines))
    cap = trc.read(path, chunk_chars=50)
    assert cap.n_frames == 120
    np.testing.assert_array_equal(cap.meta["frame_numbers"], np.arange(1, 121))
    warned = any("NumFrames says" in w for w in cap.meta.get("warnings", []))
    assert warned == (declared != "120")


def test_a_bad_numframes_is_still_said_after_the_data(tmp_path):
    path = _written(tmp_path)
    lines = _lines_of(path)
    values = lines[2].split("\t")
    values[2] = "lots"
    lines[2] = "\t".join(values)
    path.write_text("\n".join(lines))
    with pytest.raises(CaptureError, match="NumFrames is not a number") as err:
        trc.read(path, chunk_chars=64)
    assert err.value.line == 3
    lines[60] = lines[60].replace("\t", "\tbad", 1)  # a bad row is found first, as before
    path.write_text("\n".join(lines))
    with pytest.raises(CaptureError, match="not a number: 'bad") as err:
        trc.read(path, chunk_chars=64)
    assert err.value.line == 61


@pytest.mark.parametrize("keep", [1, 2, 3, 4])
def test_a_header_cut_off_in_small_chunks(tmp_path, keep):
    path = _written(tmp_path)
    path.write_text("\n".join(_lines_of(path)[:keep]) + "\n")
    with pytest.raises(CaptureError, match="header cut off") as err:
        trc.read(path, chunk_chars=3)
    assert err.value.line == keep + 1


def test_text_captures_read_the_same_in_chunks(tmp_path):
    rng = np.random.default_rng(8)
    frames = rng.normal(0.0, 20.0, (50, 4, 3))
    frames[3, 1] = np.nan
    path = tmp_path / "c.txt"
    text.write(Capture(frames, ["a", "b", "c", "d"], rate=30.0), path)
    whole = text.read(path)
    for chunk in (1, 7, 333):
        back = text.read(path, chunk_chars=chunk)
        np.testing.assert_array_equal(back.frames, whole.frames)
        assert back.names == whole.names and back.rate == whole.rate
    lines = path.read_text().split("\n")
    lines[40] = lines[40] + " 1.0"
    path.write_text("\n".join(lines))
    with pytest.raises(CaptureError, match="expected 12 numbers") as err:
        text.read(path, chunk_chars=64)
    assert err.value.line == 41


def test_the_row_buffer_grows_from_a_short_guess_and_trims():
    buf = RowBuffer(3, 1)
    for i in range(1000):
        buf.append([i, i + 0.5, -i])
    a = buf.array()
    assert a.shape == (1000, 3) and a.dtype == np.float64
    np.testing.assert_array_equal(a[:, 0], np.arange(1000))
    np.testing.assert_array_equal(a[:, 2], -np.arange(1000))
    big = RowBuffer(2, 10_000)
    big.append([1.0, 2.0])
    assert big.array().tolist() == [[1.0, 2.0]]


def test_the_writer_streams_the_same_bytes_as_one_write(tmp_path):
    # the rows go out in blocks: a block boundary changes nothing in the file
    path = _written(tmp_path, n_frames=10)
    cap = read_capture(path)
    a, b = tmp_path / "a.trc", tmp_path / "b.trc"
    trc.write(cap, a)
    with open(b, "w", encoding="utf-8", newline="") as fh:
        fh.write("\n".join(trc.header_lines(cap, "a.trc")) + "\n")
        trc.write_rows(fh, cap, block=3)
    assert a.read_bytes() == b.read_bytes()
    assert a.read_text().endswith("\t\n") and "\n\n1\t0\t" in a.read_text()
