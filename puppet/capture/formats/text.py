"""The paper's plain text capture (``.txt``): one frame a line, ``x1 y1 z1 x2 ...``, optional ``#`` headers.

Without a ``# names:`` header markers are named M1..Mm, and without ``# rate:`` 15 fps is assumed (recorded as
``meta["rate_assumed"]``); the module also holds the parsing helpers the other text readers share.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from puppet.capture.capture import Capture, CaptureError
from puppet.errors import check_user_file, read_user_text

# Layout, every header optional and allowed anywhere (missing values are written ``nan``):
#
#     # names: A B C ...
#     # rate: 15
#     # units: mm
#     # start_time: 0.0
#     x1 y1 z1 x2 y2 z2 ...      (one frame a line, 3M numbers separated by whitespace)

DEFAULT_RATE = 15.0
"""Frames per second assumed when a file does not say (the paper's capture rate)."""


CHUNK_CHARS = 1 << 22
"""Characters :func:`iter_lines` reads at a time (4 Mi: a few thousand frames of 39 markers)."""

_BREAKS = frozenset("\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029")
"""The characters ``str.splitlines`` ends a line at."""


def read_text(path: str | Path) -> str:
    """The whole text of a capture file (UTF-8, any byte order mark dropped); CaptureError naming it if absent."""
    return read_user_text(path, "capture", lambda msg, line: CaptureError(path, msg, line), missing="no such file")


def iter_lines(path: str | Path, chunk_chars: int = CHUNK_CHARS) -> Iterator[str]:
    """The lines of a capture file, exactly ``read_text(path).splitlines()``, read ``chunk_chars`` at a time so
    that a large file is never held whole; the same CaptureErrors as :func:`read_text` (missing, a directory,
    not a regular file, unreadable, not UTF-8 with the line of the first bad byte)."""

    def error(msg: str, line: int | None) -> CaptureError:
        return CaptureError(path, msg, line)

    check_user_file(path, "capture", error=error, missing="no such file")
    chunk_chars = max(1, int(chunk_chars))
    try:
        fh = open(path, encoding="utf-8-sig", newline="")  # noqa: SIM115 - closed below, the generator may stop
    except OSError as exc:
        raise error(f"cannot read: {exc.strerror or exc}", None) from None
    with fh:
        carry = ""
        while True:
            try:
                chunk = fh.read(chunk_chars)
            except UnicodeDecodeError:
                read_text(path)  # raises the error naming the line of the first bad byte
                raise error("not a text file (invalid UTF-8)", None) from None
            except OSError as exc:
                raise error(f"cannot read: {exc.strerror or exc}", None) from None
            if not chunk:
                break
            if carry:
                chunk = carry + chunk
            lines = chunk.splitlines()
            last = chunk[-1]
            if last not in _BREAKS:
                carry = lines.pop()  # a line cut by the chunk: it goes on in the next one
            elif last == "\r":
                carry = lines.pop() + "\r"  # a CR that may be the first half of a CRLF
            else:
                carry = ""
            yield from lines
        if carry:
            yield from carry.splitlines()


class RowBuffer:
    """Rows of ``width`` floats appended one at a time into one preallocated float64 array, so that a reader
    never holds its frames as Python lists. ``capacity`` is a guess: untouched rows cost address space, not
    memory, and the array grows in place when the guess was short; :meth:`array` trims it in place."""

    def __init__(self, width: int, capacity: int) -> None:
        self.width = int(width)
        self.n = 0
        self._data = np.empty((max(int(capacity), 1), self.width), dtype=np.float64)

    def append(self, values: Sequence[float]) -> None:
        if self.n == len(self._data):
            self._data.resize((len(self._data) * 3 // 2 + 64, self.width), refcheck=False)
        self._data[self.n] = values
        self.n += 1

    def array(self) -> np.ndarray:
        """The (n, width) rows appended; the buffer is handed over (append no more)."""
        data = self._data
        self._data = np.empty((0, self.width))
        if len(data) != self.n:
            data.resize((self.n, self.width), refcheck=False)  # realloc shrinks in place: no copy
        return data


def parse_floats(tokens: Sequence[str], path: str | Path, line: int, first_column: int = 1) -> list[float]:
    """Numbers from text tokens, ``""`` being NaN; CaptureError at the line and column of the first non-number."""
    try:
        return list(map(float, tokens))
    except ValueError:
        pass
    out = []
    for j, tok in enumerate(tokens):
        tok = tok.strip()
        if not tok:
            out.append(np.nan)
            continue
        try:
            out.append(float(tok))
        except ValueError:
            raise CaptureError(path, f"not a number: {tok!r} (column {j + first_column})", line) from None
    return out


def _quantum(t: np.ndarray) -> float:
    """The decimal resolution the time stamps were printed with (0 when they look unrounded)."""
    scale = max(1.0, float(np.max(np.abs(t))))
    for k in range(7):
        q = 10.0**-k
        tol = max(1e-6, 64 * np.finfo(np.float64).eps * scale / q)
        if np.all(np.abs(t / q - np.round(t / q)) < tol):
            return q
    return 0.0


def rate_from_times(times: np.ndarray) -> float | None:
    """Frame rate from per-frame time stamps (median frame step), or None with fewer than two usable stamps.

    Without dropped frames the step is refined over the whole span and snapped to a whole (else NTSC) rate within
    the stamps' printed rounding, so coarse time columns still give the exact rate.
    """
    t = np.asarray(times, dtype=np.float64)
    t = t[np.isfinite(t)]
    if t.size < 2:
        return None
    d = np.diff(t)
    step = float(np.median(d))
    if not np.isfinite(step) or step <= 0:
        return None
    span = step * (t.size - 1)
    if np.all(np.abs(d - step) < 0.5 * step):
        span = float(t[-1] - t[0])
        step = span / (t.size - 1)
    rate = 1.0 / step
    # the stamps' rounding bounds the error of the span, and so of the rate
    slack = max(rate * _quantum(t) / span, 1e-9 * rate)
    for candidate in (round(rate), round(rate * 1.001) / 1.001):
        if candidate > 0 and abs(rate - candidate) <= slack:
            return float(candidate)
    return float(f"{rate:.12g}")  # drop float noise from the division


def make_capture(path: str | Path, **fields) -> Capture:
    """Build a Capture, turning its validation errors (duplicate names, bad rate) into a CaptureError."""
    try:
        return Capture(**fields)
    except ValueError as exc:
        raise CaptureError(path, str(exc)) from None


def format_float(x: float) -> str:
    """Shortest text that reads back as exactly the same float (``nan`` for NaN)."""
    return repr(float(x))


def _header_float(path: str | Path, key: str, value: str, line: int) -> float:
    try:
        return float(value)
    except ValueError:
        raise CaptureError(path, f"{key} is not a number: {value!r}", line) from None


def read(path: str | Path, chunk_chars: int = CHUNK_CHARS) -> Capture:
    """Read a plain text capture (one frame a line, 3M numbers) into a Capture, ``chunk_chars`` characters of
    the file at a time and each frame straight into the frame array."""
    names: list[str] | None = None
    names_line = 0
    rate: float | None = None
    units = "mm"
    start_time = 0.0
    width: int | None = None
    rows: RowBuffer | None = None
    for lineno, raw in enumerate(iter_lines(path, chunk_chars), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            key, sep, value = line[1:].partition(":")
            if not sep:
                continue
            key = key.strip().lower()
            value = value.strip()
            if key == "names":
                names = value.split()
                names_line = lineno
                if not names:
                    raise CaptureError(path, "empty names header", lineno)
                if rows is not None and width != 3 * len(names):
                    raise CaptureError(path, f"{len(names)} names for frames of {width} numbers", lineno)
            elif key == "rate":
                rate = _header_float(path, "rate", value, lineno)
                if not (np.isfinite(rate) and rate > 0):
                    raise CaptureError(path, f"frame rate must be positive, got {value}", lineno)
            elif key == "units":
                units = value or units
            elif key in ("start_time", "start"):
                start_time = _header_float(path, "start_time", value, lineno)
            continue
        tokens = line.split()
        if width is None:
            width = 3 * len(names) if names is not None else len(tokens)
            if width % 3:
                raise CaptureError(path, f"{width} numbers on a frame line, not a multiple of 3 (x y z)", lineno)
        if len(tokens) != width:
            why = f" ({len(names)} markers named on line {names_line})" if names is not None else ""
            raise CaptureError(path, f"expected {width} numbers{why}, got {len(tokens)}", lineno)
        values = parse_floats(tokens, path, lineno)
        if rows is None:
            # room for the file size over this line's length, at most what the file can hold (a frame line
            # has at least 2 x width - 1 characters); untouched room costs no memory
            size = Path(path).stat().st_size
            rows = RowBuffer(width, min(int(size / (len(raw) + 1) * 1.05) + 16, size // (2 * width) + 1))
        rows.append(values)
    if rows is None or width is None:
        raise CaptureError(path, "no frames")
    frames = rows.array().reshape(rows.n, width // 3, 3)
    meta: dict = {}
    if names is None:
        names = [f"M{i + 1}" for i in range(width // 3)]
    if rate is None:
        rate = DEFAULT_RATE
        meta["rate_assumed"] = True
    return make_capture(path, frames=frames, names=names, rate=rate, units=units, start_time=start_time, meta=meta)


def write(capture: Capture, path: str | Path) -> None:
    """Write a Capture as plain text with names, rate, units and start time headers (exact float round trip)."""
    bad = [n for n in capture.names if not n or any(c.isspace() for c in n)]
    if bad:
        raise CaptureError(path, f"marker names with whitespace cannot be written as text: {bad[:5]}")
    lines = [
        f"# facepuppet capture: {capture.n_frames} frames, {capture.n_markers} markers, x1 y1 z1 x2 ... a frame",
        "# names: " + " ".join(capture.names),
        f"# rate: {format_float(capture.rate)}",
        f"# units: {capture.units}",
        f"# start_time: {format_float(capture.start_time)}",
    ]
    lines.extend(" ".join(map(repr, row)) for row in capture.flat().tolist())
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


class CsvTable:
    """A CSV capture's header and rows, read once: ``cells`` the header (stripped, trailing empty cells dropped),
    :meth:`rows` the data rows. The sniffing reader hands the same table on to the dialect's reader, so a file
    is read once whichever dialect it is."""

    def __init__(self, path: str | Path) -> None:
        self.path = path
        self._reader = csv.reader(io.StringIO(read_text(path), newline=""), skipinitialspace=True)
        try:
            header = next(self._reader, None)
        except csv.Error as exc:
            raise CaptureError(path, f"bad CSV: {exc}", self._reader.line_num) from None
        if header is None or not any(c.strip() for c in header):
            raise CaptureError(path, "empty file: no CSV header", 1)
        cells = [c.strip() for c in header]
        while cells and not cells[-1]:
            cells.pop()
        self.cells = cells

    def rows(self, width: int) -> Iterator[tuple[int, list[str]]]:
        """Each non-blank data row with its line number, exactly ``width`` fields (empty fields past the end are
        dropped); a row of another width or a CSV syntax error is a CaptureError naming the line."""
        reader = self._reader
        try:
            for fields in reader:
                if not fields or not any(f.strip() for f in fields):
                    continue
                if len(fields) > width and not any(f.strip() for f in fields[width:]):
                    del fields[width:]
                if len(fields) != width:
                    raise CaptureError(self.path, f"expected {width} fields, got {len(fields)}", reader.line_num)
                yield reader.line_num, fields
        except csv.Error as exc:
            raise CaptureError(self.path, f"bad CSV: {exc}", reader.line_num) from None
