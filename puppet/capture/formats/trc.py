"""Motion Analysis TRC files (``.trc``), read and written in the tab-separated layout Cortex writes.

TRC is the common text exchange format of optical motion capture (Cortex, OpenSim, Vicon exports), so captures
recorded elsewhere come in, and ours go out, through it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from puppet.capture.capture import Capture, CaptureError
from puppet.capture.formats.text import format_float, make_capture, parse_floats, read_text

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


def read(path: str | Path) -> Capture:
    """Read a TRC file into a Capture: rate and units from the header, start time from the first row's Time."""
    lines = read_text(path).splitlines()

    def need(index: int, what: str) -> str:
        if index >= len(lines):
            raise CaptureError(path, f"header cut off: missing the {what} line", index + 1)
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
    rows: list[list[float]] = []
    frame_numbers: list[float] = []
    times: list[float] = []
    for lineno in range(6, len(lines) + 1):
        line = lines[lineno - 1]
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
        frame_numbers.append(values_[0])
        times.append(values_[1])
        rows.append(values_[2:])
    if not rows:
        raise CaptureError(path, "no frames")

    declared_frames = _number(path, header, "NumFrames", 3)
    if declared_frames is not None and int(declared_frames) != len(rows):
        warnings.append(
            f"NumFrames says {int(declared_frames)} but the file has {len(rows)} frames; using the data"
        )

    frames = np.array(rows, dtype=np.float64).reshape(len(rows), n_markers, 3)
    start_time = times[0] if np.isfinite(times[0]) else 0.0
    meta: dict = {"trc": header, "frame_numbers": np.array(frame_numbers)}
    if warnings:
        meta["warnings"] = warnings
    return make_capture(
        path, frames=frames, names=names, rate=rate, units=units, start_time=float(start_time), meta=meta
    )


def _value(x: float) -> str:
    """A coordinate with at most 6 decimals (a micrometre in mm: what capture software writes), trailing zeros
    dropped; empty for a missing marker."""
    if x != x:
        return ""
    text = f"{x:.6f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def write(capture: Capture, path: str | Path) -> None:
    """Write a Capture as a Motion Analysis TRC file; missing markers become empty fields."""
    bad = [n for n in capture.names if not n or "\t" in n or "\n" in n or "\r" in n]
    if bad:
        raise CaptureError(path, f"marker names with tabs or line breaks cannot be written to TRC: {bad[:5]}")
    n, m = capture.n_frames, capture.n_markers
    rate = format_float(capture.rate)
    header_values = (rate, rate, str(n), str(m), capture.units, rate, "1", str(n))
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{Path(path).name}",
        "\t".join(_KEYS),
        "\t".join(header_values),
        "Frame#\tTime\t" + "".join(f"{name}\t\t\t" for name in capture.names),
        "\t\t" + "\t".join(f"X{i}\tY{i}\tZ{i}" for i in range(1, m + 1)),
        "",
    ]
    times = capture.times.tolist()
    for i, row in enumerate(capture.flat().tolist()):
        # a tab after the last value too, so a missing last marker still has its three fields (OpenSim counts)
        lines.append(f"{i + 1}\t{_value(times[i])}\t" + "\t".join(map(_value, row)) + "\t")
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write("\n".join(lines) + "\n")
