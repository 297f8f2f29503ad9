"""Comma-separated captures (``.csv``) in two dialects told apart by the header; OpenFace and Live Link Face
(ARKit weight) files are handed on to their readers.

Spreadsheets and trackers export named ``NAME_x,NAME_y,NAME_z`` columns, MediaPipe tracks ``x0,y0,z0,...``, an
iPhone ARKit names (``Timecode,BlendshapeCount,EyeBlinkLeft,...``), and all must load without the user saying
which.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np

from puppet.capture.capture import Capture, CaptureError
from puppet.capture.formats import livelinkface, openface
from puppet.capture.formats.text import (
    DEFAULT_RATE,
    CsvTable,
    format_float,
    make_capture,
    parse_floats,
    rate_from_times,
)
from puppet.capture.weights import WeightCapture

# Named CSV: an optional ``frame`` and/or ``time``/``time_s`` column, then ``NAME_x,NAME_y,NAME_z`` (or
# ``NAME:X,NAME:Y,NAME:Z``, any case) triplets. Landmark CSV (a MediaPipe 468-landmark track):
# ``frame,time_s,x0,y0,z0,x1,...``, markers named ``L0``, ``L1``, .... Empty fields are missing values. The rate
# comes from the time column (median frame step); without one 15 fps is assumed (``meta["rate_assumed"]``). CSV
# stores no units: named files are taken as mm and landmark files as px (MediaPipe's image pixels), with
# ``meta["units_assumed"]`` set.

_FRAME_COLUMNS = {"frame", "frame#", "frame_number"}
_TIME_COLUMNS = {"time", "time_s", "timestamp", "t"}
_NAMED = re.compile(r"^(?P<name>.+?)(?:_|:)(?P<axis>[xyz])$", re.IGNORECASE)
_LANDMARK = re.compile(r"^(?P<axis>[xyz])(?P<index>\d+)$", re.IGNORECASE)


class _Layout:
    """Where the frame, time and marker coordinate columns sit in a CSV header."""

    def __init__(self, dialect: str, names: list[str], time_col: int | None, first: int, width: int) -> None:
        self.dialect = dialect
        self.names = names
        self.time_col = time_col
        self.first = first
        self.width = width


def _leading(cells: list[str]) -> tuple[int | None, int]:
    """Index of the time column (or None) and the number of leading frame/time columns."""
    time_col = None
    i = 0
    while i < len(cells) and i < 2:
        low = cells[i].lower()
        if low in _FRAME_COLUMNS:
            i += 1
        elif low in _TIME_COLUMNS and time_col is None:
            time_col = i
            i += 1
        else:
            break
    return time_col, i


def _sniff(path: str | Path, cells: list[str]) -> _Layout:
    time_col, first = _leading(cells)
    coords = cells[first:]
    if not coords:
        raise CaptureError(path, "the CSV header has no marker coordinate columns", 1)
    if len(coords) % 3:
        raise CaptureError(path, f"{len(coords)} coordinate columns, not a multiple of 3 (x, y, z)", 1)
    triplets = [coords[k : k + 3] for k in range(0, len(coords), 3)]
    landmark = [[_LANDMARK.match(c) for c in t] for t in triplets]
    if all(all(landmark_t) for landmark_t in landmark):
        for i, t in enumerate(landmark):
            if [m["axis"].lower() for m in t] != ["x", "y", "z"] or any(int(m["index"]) != i for m in t):
                col = first + 3 * i + 1
                raise CaptureError(
                    path, f"landmark columns out of order at column {col}: expected x{i},y{i},z{i}", 1
                )
        return _Layout("landmarks", [f"L{i}" for i in range(len(triplets))], time_col, first, len(cells))
    names = []
    for i, t in enumerate(triplets):
        m = [_NAMED.match(c) for c in t]
        ok = all(m) and [x["axis"].lower() for x in m] == ["x", "y", "z"]
        if ok and len({x["name"] for x in m}) == 1:
            names.append(m[0]["name"])
            continue
        col = first + 3 * i + 1
        got = ",".join(t)
        raise CaptureError(
            path,
            f"unrecognised CSV header at column {col}: expected NAME_x,NAME_y,NAME_z or x{i},y{i},z{i}; "
            f"got {got!r}",
            1,
        )
    return _Layout("named", names, time_col, first, len(cells))


def read(path: str | Path, dialect: str | None = None) -> Capture | WeightCapture:
    """Read a CSV capture, sniffing the dialect (named, landmark, OpenFace or Live Link Face) from its header.

    ``dialect`` (``"named"``, ``"landmarks"``, ``"openface"`` or ``"livelinkface"``) insists on one and fails on
    any other. A Live Link Face or ARKit weight CSV reads as a :class:`WeightCapture`.
    """
    table = CsvTable(path)
    cells = table.cells
    if openface.is_openface_header(cells):
        if dialect not in (None, "openface"):
            raise CaptureError(path, f"this is an OpenFace CSV, not a {dialect} CSV", 1)
        return openface.read(path, table)
    if dialect == "openface":
        raise CaptureError(path, "not an OpenFace CSV (no frame, timestamp, success and X_0.. columns)", 1)
    if livelinkface.is_arkit_header(cells):
        if dialect not in (None, "livelinkface"):
            raise CaptureError(path, f"this is a Live Link Face (ARKit weight) CSV, not a {dialect} CSV", 1)
        return livelinkface.read(path, table=table)
    if dialect == "livelinkface":
        return livelinkface.read(path, table=table)  # names what the header lacks
    layout = _sniff(path, cells)
    if dialect is not None and layout.dialect != dialect:
        raise CaptureError(path, f"this is a {layout.dialect} CSV, not a {dialect} CSV", 1)

    width = layout.width
    rows = [parse_floats(fields, path, line) for line, fields in table.rows(width)]
    if not rows:
        raise CaptureError(path, "no frames")
    body = np.array(rows, dtype=np.float64)
    frames = body[:, layout.first :].reshape(len(rows), len(layout.names), 3)
    meta: dict = {"csv_dialect": layout.dialect, "units_assumed": True}
    rate = None
    start_time = 0.0
    if layout.time_col is not None:
        times = body[:, layout.time_col]
        rate = rate_from_times(times)
        finite = times[np.isfinite(times)]
        if finite.size:
            start_time = float(times[0]) if np.isfinite(times[0]) else float(finite[0])
    if rate is None:
        rate = DEFAULT_RATE
        meta["rate_assumed"] = True
    units = "px" if layout.dialect == "landmarks" else "mm"
    return make_capture(
        path, frames=frames, names=layout.names, rate=rate, units=units, start_time=start_time, meta=meta
    )


def read_landmarks(path: str | Path) -> Capture:
    """Read a landmark CSV (``frame,time_s,x0,y0,z0,...``), failing on any other dialect."""
    return read(path, dialect="landmarks")


def _value(x: float) -> str:
    return "" if x != x else repr(x)


def write(capture: Capture, path: str | Path, dialect: str = "named") -> None:
    """Write a Capture as CSV: ``frame,time,NAME_x,NAME_y,NAME_z,...`` (named) or ``frame,time_s,x0,...``.

    Missing values are empty fields; the landmark dialect keeps no names (they read back as L0, L1, ...).
    """
    if dialect == "named":
        header = ["frame", "time"]
        for name in capture.names:
            header += [f"{name}_x", f"{name}_y", f"{name}_z"]
    elif dialect == "landmarks":
        header = ["frame", "time_s"]
        for i in range(capture.n_markers):
            header += [f"x{i}", f"y{i}", f"z{i}"]
    else:
        raise ValueError(f"unknown CSV dialect {dialect!r}; use 'named' or 'landmarks'")
    times = capture.times.tolist()
    with open(path, "w", encoding="utf-8", newline="") as fh:
        out = csv.writer(fh, lineterminator="\n")
        out.writerow(header)
        for i, row in enumerate(capture.flat().tolist()):
            out.writerow([str(i), format_float(times[i]), *map(_value, row)])


def write_landmarks(capture: Capture, path: str | Path) -> None:
    """Write a Capture in the landmark dialect (``frame,time_s,x0,y0,z0,...``)."""
    write(capture, path, dialect="landmarks")
