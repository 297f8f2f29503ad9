"""ARKit blendshape captures as CSV: Epic's Live Link Face recordings and plain ARKit weight tables.

An iPhone performance is weights, not markers, so these files read as a :class:`WeightCapture`. Live Link Face
writes ``Timecode,BlendshapeCount,EyeBlinkLeft,...,TongueOut,HeadYaw,HeadPitch,HeadRoll,LeftEyeYaw,...`` with
timecodes ``HH:MM:SS:FF.fff``; other tools write a header of ARKit names (any spelling :func:`canonical` takes),
perhaps after ``frame``/``time`` columns.
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np

from puppet.capture.arkit import ARKIT_NAMES, arkit_from_rig, canonical, rig_targets
from puppet.capture.capture import CaptureError
from puppet.capture.formats.text import CsvTable, parse_floats, rate_from_times
from puppet.capture.weights import WeightCapture

# Timecodes. FF is the frame within the second on the timecode's own frame base (Live Link Face: 60, whatever
# the capture rate), with a fractional sub-frame. The base is the largest FF seen plus one, snapped up to a
# standard base (dropped frames near the wrap must not make it 59); a file that never crosses a second cannot show
# it and is taken as 60 (``meta["timecode_rate_assumed"]``). ``times`` are the timecodes' seconds from the first
# frame (a midnight wrap is undone). The rate is the base over the median step in whole frames: the steps are not
# exact (the shipped take's 1,628 frames, about one timecode frame apart, span 27.16 s, 59.9 fps, from an iPhone
# tracking at 60), so the nominal rate is the useful one. Where the step is no whole number of frames, the rate
# is measured from the times. Rotations are radians, as the app
# writes them; all-zero head or eye columns (the app's "no head rotation") read as None.

DEFAULT_RATE = 60.0
"""Frames per second assumed for a file with no timecodes and no time column (ARKit face tracking's rate)."""

BLENDSHAPE_COUNT = 61
"""What Live Link Face writes in its ``BlendshapeCount`` column (the 52 weights and 9 rotations)."""

HEAD_COLUMNS = ("HeadYaw", "HeadPitch", "HeadRoll")
EYE_COLUMNS = ("LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll")

_BASES = (24, 25, 30, 48, 50, 60, 120)
_TIMECODE = re.compile(r"^(\d{1,2}):(\d{1,2}):(\d{1,2})[:;](\d{1,3}(?:\.\d*)?)$")
_FRAME_COLUMNS = {"frame", "frame#", "frame_number", "frames"}
_TIME_COLUMNS = {"time", "time_s", "timestamp", "t", "seconds"}
_ROTATIONS = {c.lower(): c for c in HEAD_COLUMNS + EYE_COLUMNS}


def _column_kind(cell: str) -> str | None:
    """What a header cell is: ``timecode``, ``count``, ``frame``, ``time``, a rotation or ARKit name, or None."""
    low = cell.strip().lower()
    if low == "timecode":
        return "timecode"
    if low == "blendshapecount":
        return "count"
    if low in _FRAME_COLUMNS:
        return "frame"
    if low in _TIME_COLUMNS:
        return "time"
    rot = _ROTATIONS.get(low.replace("_", ""))
    if rot is not None:
        return rot
    name = canonical(cell)
    return None if name is None else f"w:{name}"


def is_arkit_header(cells: list[str]) -> bool:
    """True when a CSV header (cells stripped) is a Live Link Face or ARKit weight header: it has a ``Timecode``
    column and an ARKit name, or at least half of its columns other than frame and time are ARKit names."""
    kinds = [_column_kind(c) for c in cells]
    weights = sum(1 for k in kinds if k is not None and k.startswith("w:"))
    if not weights:
        return False
    if "timecode" in kinds:
        return True
    rest = [k for k in kinds if k not in ("frame", "time")]
    known = sum(1 for k in rest if k is not None)
    return 2 * known >= len(rest)


class _Header:
    """Where each kind of column sits."""

    def __init__(self, path: str | Path, cells: list[str]) -> None:
        self.width = len(cells)
        self.timecode: int | None = None
        self.count: int | None = None
        self.time: int | None = None
        self.weights: list[int] = []
        self.names: list[str] = []
        self.rotations: dict[str, int] = {}
        seen: dict[str, int] = {}
        for j, cell in enumerate(cells):
            kind = _column_kind(cell)
            if kind is None:
                raise CaptureError(
                    path,
                    f"column {j + 1} {cell!r} is not an ARKit blendshape (EyeBlinkLeft, jawOpen, ...), a head or "
                    "eye rotation, or a Timecode/frame/time column",
                    1,
                )
            if kind in seen:
                raise CaptureError(path, f"columns {seen[kind] + 1} and {j + 1} are both {kind.split(':')[-1]}", 1)
            seen[kind] = j
            if kind == "timecode":
                self.timecode = j
            elif kind == "count":
                self.count = j
            elif kind == "time":
                self.time = j
            elif kind.startswith("w:"):
                self.weights.append(j)
                self.names.append(cell.strip())
            elif kind != "frame":
                self.rotations[kind] = j
        if not self.weights:
            raise CaptureError(path, "the header has no ARKit blendshape columns (EyeBlinkLeft, JawOpen, ...)", 1)
        for group in (HEAD_COLUMNS, EYE_COLUMNS):
            have = [c for c in group if c in self.rotations]
            if have and len(have) < len(group):
                lacking = ", ".join(c for c in group if c not in self.rotations)
                raise CaptureError(path, f"the header has {', '.join(have)} but not {lacking}", 1)


def _parse_timecode(path: str | Path, text: str, line: int, column: int) -> tuple[int, float]:
    """Whole seconds of the day and the (fractional) frame number of one ``HH:MM:SS:FF.fff`` timecode."""
    m = _TIMECODE.match(text.strip())
    if m is not None:
        h, mi, s = int(m[1]), int(m[2]), int(m[3])
        if h < 24 and mi < 60 and s < 60:
            return h * 3600 + mi * 60 + s, float(m[4])
    raise CaptureError(path, f"bad timecode {text!r} (column {column}): expected HH:MM:SS:FF.fff", line)


def _timecode_base(seconds: np.ndarray, frames: np.ndarray) -> tuple[int, bool]:
    """The timecode's frame base from the data, and whether it had to be assumed (no second boundary crossed)."""
    top = math.floor(float(frames.max())) + 1
    above = [b for b in _BASES if b >= top]
    crossed = bool(np.any(seconds[1:] != seconds[:-1]))
    if not crossed and top <= 60:
        return 60, True
    return (above[0] if above else top), False


def _sensible(rate: float) -> float:
    """A measured rate rounded: to a whole rate within 1 %, else to three decimals."""
    whole = round(rate)
    if whole > 0 and abs(rate - whole) <= 0.01 * whole:
        return float(whole)
    return round(rate, 3)


def _rate_from_timecodes(times: np.ndarray, base: int) -> float | None:
    """The capture rate: the base over the median step in whole timecode frames, else measured from the times."""
    if times.size < 2:
        return None
    step = float(np.median(np.diff(times))) * base
    if not step > 0:
        return None
    k = round(step)
    if k >= 1 and abs(step - k) <= 0.1 * k:
        return base / k
    measured = rate_from_times(times)
    return None if measured is None else _sensible(measured)


def _finite(a: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(a), a, np.nan)


def read(path: str | Path, rate: float | None = None, table: CsvTable | None = None) -> WeightCapture:
    """Read a Live Link Face CSV or a plain ARKit weight CSV into a WeightCapture (``table``: the file already
    opened by the CSV sniffer).

    ``rate`` is the frame rate for a file with neither timecodes nor a time column (default 60 fps). Weights keep
    the file's column names and order; NaN, inf and empty fields read as NaN (missing).
    """
    table = table or CsvTable(path)
    layout = _Header(path, table.cells)
    width = layout.width
    numeric = [j for j in range(width) if j != layout.timecode]
    tc_col = layout.timecode

    rows: list[list[float]] = []
    seconds: list[int] = []
    frames: list[float] = []
    first_timecode: str | None = None
    for line, fields in table.rows(width):
        if tc_col is not None:
            s, f = _parse_timecode(path, fields[tc_col], line, tc_col + 1)
            seconds.append(s)
            frames.append(f)
            if first_timecode is None:
                first_timecode = fields[tc_col].strip()
        try:
            rows.append([float(fields[j]) for j in numeric])
        except ValueError:  # empty fields are NaN; anything else names its column
            rows.append([parse_floats([fields[j]], path, line, first_column=j + 1)[0] for j in numeric])
    if not rows:
        raise CaptureError(path, "no frames")

    body = np.full((len(rows), width), np.nan)
    body[:, numeric] = np.array(rows, dtype=np.float64)
    meta: dict = {"format": "livelinkface" if tc_col is not None else "arkit-csv"}
    times: np.ndarray | None = None
    capture_rate: float | None = None
    if tc_col is not None:
        secs = np.array(seconds, dtype=np.int64)
        ff = np.array(frames, dtype=np.float64)
        base, assumed = _timecode_base(secs, ff)
        t = secs + ff / base
        back = np.diff(t) < -43200.0  # past midnight
        if back.any():
            t = t + 86400.0 * np.concatenate([[0], np.cumsum(back)])
        times = t - t[0]
        capture_rate = _rate_from_timecodes(times, base)
        meta["timecode_rate"] = base
        meta["timecode_start"] = first_timecode
        if assumed:
            meta["timecode_rate_assumed"] = True
        if times.size > 1 and times[-1] > 0:
            meta["measured_rate"] = round((times.size - 1) / float(times[-1]), 4)
    elif layout.time is not None:
        t = body[:, layout.time]
        capture_rate = rate_from_times(t)
        ok = np.isfinite(t)
        if ok.any():
            times = t - t[np.argmax(ok)]
    if capture_rate is None:
        capture_rate = DEFAULT_RATE if rate is None else float(rate)
        meta["rate_assumed"] = True
        if tc_col is None and layout.time is None:
            times = None
    if layout.count is not None:
        counts = body[:, layout.count]
        if np.all(counts == counts[0]):
            meta["blendshape_count"] = int(counts[0]) if np.isfinite(counts[0]) else None

    rotations: dict[str, np.ndarray | None] = {}
    for key, group in (("head", HEAD_COLUMNS), ("eyes", EYE_COLUMNS)):
        if group[0] not in layout.rotations:
            rotations[key] = None
            continue
        r = _finite(body[:, [layout.rotations[c] for c in group]])
        if np.all(r == 0.0):
            meta[f"{key}_untracked"] = True
            rotations[key] = None
        else:
            rotations[key] = r
    try:
        return WeightCapture(
            weights=_finite(body[:, layout.weights]),
            names=layout.names,
            rate=capture_rate,
            times=times,
            head=rotations["head"],
            eyes=rotations["eyes"],
            source=str(path),
            meta=meta,
        )
    except ValueError as exc:
        raise CaptureError(path, str(exc)) from None


def _format_timecode(frame_millis: int, base: int) -> str:
    """``HH:MM:SS:FF.fff`` from a time in thousandths of a timecode frame."""
    whole, frac = divmod(frame_millis, 1000)
    secs, ff = divmod(whole, base)
    secs %= 86400
    return f"{secs // 3600:02d}:{secs // 60 % 60:02d}:{secs % 60:02d}:{ff:02d}.{frac:03d}"


def _number(x: float) -> str:
    return f"{x:.6f}" if math.isfinite(x) else ""


def _write_base(capture: WeightCapture) -> int:
    """The timecode base to write: the one the capture was read with, else 60 (above 60 fps, the rate itself)."""
    try:
        base = int(capture.meta.get("timecode_rate", 60))
    except (TypeError, ValueError):
        base = 60
    if base not in _BASES:
        base = 60
    if capture.rate > base and round(capture.rate) in _BASES:
        base = round(capture.rate)
    return base


def write(capture: WeightCapture, path: str | Path, base: int | None = None) -> None:
    """Write a WeightCapture in Live Link Face's layout: timecodes at the capture's times, ``BlendshapeCount`` 61,
    the 52 ARKit weights, head and eye rotations (zeros where the capture has none), six decimals.

    Weights are matched to ARKit names in any spelling; rig weights (``browInnerUp_L``/``_R``) are folded into
    ARKit's unsplit shapes; weights with no ARKit name (the rig's ``cheekRaiser_L``) are left out and an ARKit
    shape the capture lacks is 0. Missing (NaN) values are empty fields. The timecodes start where the capture's
    ``meta["timecode_start"]`` says (else at midnight), on its ``meta["timecode_rate"]`` base (else 60), or on
    ``base`` frames a second when given (an export picks the base its importers infer).
    """
    if not isinstance(capture, WeightCapture):
        raise CaptureError(
            path, "Live Link Face files hold blendshape weights; this is a marker capture (write .trc, .c3d, ...)"
        )
    if not any(rig_targets(a, capture.names) for a in ARKIT_NAMES):
        raise CaptureError(path, f"no ARKit blendshape weights to write (weights: {', '.join(capture.names[:6])})")
    n = capture.n_frames
    weights = arkit_from_rig(capture.weights, capture.names)
    head = np.zeros((n, 3)) if capture.head is None else np.asarray(capture.head, dtype=np.float64)
    eyes = np.zeros((n, 6)) if capture.eyes is None else np.asarray(capture.eyes, dtype=np.float64)
    base = _write_base(capture) if base is None else int(base)
    start = 0.0
    first = capture.meta.get("timecode_start")
    if isinstance(first, str):
        try:
            s, f = _parse_timecode(path, first, 1, 1)
            start = s * base + min(f, base - 0.001)
        except CaptureError:
            start = 0.0
    times = np.asarray(capture.times, dtype=np.float64)
    if times.shape != (n,) or not np.all(np.isfinite(times)):
        times = np.arange(n) / capture.rate
    if n:
        times = times - times[0]
    millis = np.round((start + times * base) * 1000.0).astype(np.int64)

    header = ["Timecode", "BlendshapeCount", *ARKIT_NAMES, *HEAD_COLUMNS, *EYE_COLUMNS]
    values = np.concatenate([weights, head, eyes], axis=1).tolist()
    with open(path, "w", encoding="utf-8", newline="") as fh:
        out = csv.writer(fh, lineterminator="\n")
        out.writerow(header)
        for i in range(n):
            out.writerow([_format_timecode(int(millis[i]), base), str(BLENDSHAPE_COUNT), *map(_number, values[i])])
