"""Motion Analysis TRC files (``.trc``), read and written in the tab-separated layout Cortex writes.

TRC is the common text exchange format of optical motion capture (Cortex, OpenSim, Vicon exports), so captures
recorded elsewhere come in, and ours go out, through it.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import TextIO

import numpy as np

from puppet.capture.capture import Capture, CaptureError
from puppet.capture.formats.text import (
    CHUNK_CHARS,
    RowBuffer,
    format_float,
    iter_lines,
    make_capture,
    parse_floats,
)

# Layout (tab-separated; the fifth line numbers the coordinates, a blank line precedes the data):
#
#     PathFileType  4  (X/Y/Z)  name.trc
#     DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
#     60.00     60.00       2000       39          mm     60.00         1                   2000
#     Frame#  Time  A        B        ...
#                   X1 Y1 Z1 X2 Y2 Z2 ...
#
#     1       0.000 x  y  z  x  y  z  ...
#
# A missing marker is three empty fields (``nan`` is accepted too). Trailing tabs, CRLF line ends, a missing blank
# line and a NumFrames that disagrees with the data are tolerated: the data wins and ``meta["warnings"]`` says so.

_KEYS = (
    "DataRate",
    "CameraRate",
    "NumFrames",
    "NumMarkers",
    "Units",
    "OrigDataRate",
    "OrigDataStartFrame",
    "OrigNumFrames",
)


def _fields(line: str) -> list[str]:
    """Tab-separated fields with trailing empty fields removed."""
    fields = line.split("\t")
    while fields and not fields[-1].strip():
        fields.pop()
    return [f.strip() for f in fields]


def _number(path: str | Path, header: dict[str, str], key: str, line: int) -> float | None:
    value = header.get(key, "")
    if not value:
        return None
    try:
        number = float(value)
    except ValueError:
        raise CaptureError(path, f"{key} is not a number: {value!r}", line) from None
    if not np.isfinite(number):
        raise CaptureError(path, f"{key} is not a finite number: {value!r}", line)
    return number


def read(path: str | Path, chunk_chars: int = CHUNK_CHARS) -> Capture:
    """Read a TRC file into a Capture: rate and units from the header, start time from the first row's Time.

    The file is read ``chunk_chars`` characters at a time and each row parsed straight into the frame array, so a
    large file takes little more memory than its frames as float64."""
    source = iter_lines(path, chunk_chars)
    lines: list[str] = []  # the header lines, pulled from the file as they are needed

    def need(index: int, what: str) -> str:
        while len(lines) <= index:
            line = next(source, None)
            if line is None:
                raise CaptureError(path, f"header cut off: missing the {what} line", index + 1)
            lines.append(line)
        return lines[index]

    first = need(0, "PathFileType").split()
    if not first or first[0] != "PathFileType":
        raise CaptureError(path, "not a TRC file: the first line does not start with PathFileType", 1)
    # keys and values are single words: split on any run of whitespace (OpenSim writes double tabs here)
    keys = need(1, "DataRate/CameraRate/NumFrames/... keys").split()
    values = need(2, "DataRate/CameraRate/NumFrames/... values").split()
    if "DataRate" not in keys:
        raise CaptureError(path, "header line 2 has no DataRate key", 2)
    if len(values) < len(keys):
        values += [""] * (len(keys) - len(values))
    header = dict(zip(keys, values, strict=False))

    names_fields = need(3, "Frame#/Time/marker names").split("\t")
    if not names_fields or names_fields[0].strip() != "Frame#":
        raise CaptureError(path, "expected the Frame#/Time/marker names line", 4)
    names = [f.strip() for f in names_fields[2:] if f.strip()]
    need(4, "X1/Y1/Z1 coordinate labels")
    if not names:
        raise CaptureError(path, "no marker names on the Frame#/Time line", 4)
    n_markers = len(names)

    rate = _number(path, header, "DataRate", 3)
    if rate is None or not (np.isfinite(rate) and rate > 0):
        camera = _number(path, header, "CameraRate", 3)
        if camera is None or not (np.isfinite(camera) and camera > 0):
            raise CaptureError(path, f"DataRate must be positive, got {header.get('DataRate')!r}", 3)
        rate = camera
    units = header.get("Units") or "mm"
    warnings: list[str] = []
    declared_markers = _number(path, header, "NumMarkers", 3)
    if declared_markers is not None and int(declared_markers) != n_markers:
        warnings.append(f"NumMarkers says {int(declared_markers)} but {n_markers} marker names are listed")

    width = 2 + 3 * n_markers
    rows: RowBuffer | None = None
    frame_numbers: list[float] = []
    times: list[float] = []
    for lineno, line in enumerate(source, start=6):
        if not line.strip():
            continue
        fields = line.split("\t")
        if len(fields) > width:
            if any(f.strip() for f in fields[width:]):
                raise CaptureError(
                    path, f"expected {width} fields (Frame#, Time, {n_markers} x 3), got more", lineno
                )
            del fields[width:]
        elif len(fields) < width:
            got = len(_fields(line))
            raise CaptureError(path, f"expected {width} fields (Frame#, Time, {n_markers} x 3), got {got}", lineno)
        values_ = parse_floats(fields, path, lineno)
        if rows is None:
            rows = RowBuffer(3 * n_markers, _capacity(path, header.get("NumFrames", ""), len(line) + 1, width))
        frame_numbers.append(values_[0])
        times.append(values_[1])
        rows.append(values_[2:])
    if rows is None:
        raise CaptureError(path, "no frames")
    n_frames = rows.n
    declared_frames = _number(path, header, "NumFrames", 3)
    if declared_frames is not None and int(declared_frames) != n_frames:
        warnings.append(
            f"NumFrames says {int(declared_frames)} but the file has {n_frames} frames; using the data"
        )

    frames = rows.array().reshape(n_frames, n_markers, 3)
    start_time = times[0] if np.isfinite(times[0]) else 0.0
    meta: dict = {"trc": header, "frame_numbers": np.array(frame_numbers)}
    if warnings:
        meta["warnings"] = warnings
    return make_capture(
        path, frames=frames, names=names, rate=rate, units=units, start_time=float(start_time), meta=meta
    )


def _capacity(path: str | Path, declared: str, row_chars: int, width: int) -> int:
    """Frames to make room for: the header's NumFrames or the file size over the first row's length, whichever
    is more (a little over: room never touched costs no memory), at most what the file could hold (a row has at
    least ``width`` characters)."""
    size = Path(path).stat().st_size
    guess = int(size / max(row_chars, 1) * 1.05) + 16
    with contextlib.suppress(ValueError, OverflowError):  # a bad NumFrames is said after the data, as before
        guess = max(guess, int(float(declared)))
    return max(1, min(guess, size // width + 1))


def _value(x: float) -> str:
    """A coordinate with at most 6 decimals (a micrometre in mm: what capture software writes), trailing zeros
    dropped; empty for a missing marker."""
    if x != x:
        return ""
    text = f"{x:.6f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def header_lines(capture: Capture, filename: str, n_frames: int | None = None) -> list[str]:
    """The five header lines and the blank line before the data, for a file called ``filename`` holding
    ``n_frames`` frames (default: the capture's)."""
    n = capture.n_frames if n_frames is None else int(n_frames)
    m = capture.n_markers
    rate = format_float(capture.rate)
    header_values = (rate, rate, str(n), str(m), capture.units, rate, "1", str(n))
    return [
        f"PathFileType\t4\t(X/Y/Z)\t{filename}",
        "\t".join(_KEYS),
        "\t".join(header_values),
        "Frame#\tTime\t" + "".join(f"{name}\t\t\t" for name in capture.names),
        "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, m + 1)),
        "",
    ]


def write_rows(fh: TextIO, capture: Capture, first_frame: int = 1, block: int = 4096) -> None:
    """Write the capture's frames as TRC data rows numbered from ``first_frame``, ``block`` frames at a time."""
    times = capture.times
    flat = capture.flat()
    for s in range(0, capture.n_frames, block):
        t = times[s : s + block].tolist()
        lines = [
            # a tab after the last value too, so a missing last marker still has its three fields (OpenSim counts)
            f"{first_frame + s + i}\t{_value(t[i])}\t" + "\t".join(map(_value, row)) + "\t\n"
            for i, row in enumerate(flat[s : s + block].tolist())
        ]
        fh.write("".join(lines))


def write(capture: Capture, path: str | Path) -> None:
    """Write a Capture as a Motion Analysis TRC file; missing markers become empty fields."""
    bad = [n for n in capture.names if not n or "\t" in n or "\n" in n or "\r" in n]
    if bad:
        raise CaptureError(path, f"marker names with tabs or line breaks cannot be written to TRC: {bad[:5]}")
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write("\n".join(header_lines(capture, Path(path).name)) + "\n")
        write_rows(fh, capture)
