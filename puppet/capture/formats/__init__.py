"""Capture file readers and writers: one entry point that picks the format by extension or by name.

Everything downstream works on :class:`puppet.capture.Capture` (marker positions) or, for ARKit performances,
:class:`puppet.capture.weights.WeightCapture` (blendshape weights), so a new format only needs a reader and a
writer registered in :data:`FORMATS`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from puppet.capture.capture import Capture, CaptureError
from puppet.capture.formats import c3d, csv, livelinkface, openface, text, trc
from puppet.capture.weights import WeightCapture


@dataclass(frozen=True)
class Format:
    """A capture file format: its name, the extensions it claims, and its reader and writer (None if read only)."""

    name: str
    extensions: tuple[str, ...]
    read: Callable[[str | Path], Capture | WeightCapture]
    write: Callable[[Capture | WeightCapture, str | Path], None] | None
    module: object
    description: str


FORMATS: dict[str, Format] = {
    f.name: f
    for f in (
        Format("text", (".txt",), text.read, text.write, text, "plain text, one frame a line: x1 y1 z1 x2 ..."),
        Format("trc", (".trc",), trc.read, trc.write, trc, "Motion Analysis TRC (tab-separated)"),
        Format("c3d", (".c3d",), c3d.read, c3d.write, c3d, "C3D binary motion capture"),
        Format(
            "csv", (".csv",), csv.read, csv.write, csv, "CSV, named NAME_x,NAME_y,NAME_z columns (auto-detected)"
        ),
        Format("landmarks", (), csv.read_landmarks, csv.write_landmarks, csv, "CSV frame,time_s,x0,y0,z0,..."),
        Format("openface", (), openface.read, openface.write, openface, "OpenFace 2.0 FeatureExtraction CSV"),
        Format(
            "livelinkface",
            (),
            livelinkface.read,
            livelinkface.write,
            livelinkface,
            "Live Link Face or ARKit blendshape CSV (weights, head and eye rotations)",
        ),
    )
}
"""Known formats by name. ``.csv`` files are sniffed: named, landmark, OpenFace and Live Link Face CSV all read as
``csv`` (the last as a :class:`WeightCapture`)."""


def _known() -> str:
    parts = []
    for f in FORMATS.values():
        ext = ", ".join(f.extensions)
        parts.append(f"{f.name} ({ext})" if ext else f.name)
    return ", ".join(parts)


def format_for(path: str | Path, format: str | None = None) -> Format:
    """The format for a file: the one named by ``format`` if given, else the one claiming the file's extension."""
    if format is not None:
        key = format.strip().lower().lstrip(".")
        if key in FORMATS:
            return FORMATS[key]
        for f in FORMATS.values():
            if f".{key}" in f.extensions:
                return f
        raise CaptureError(path, f"unknown format {format!r}; known formats: {_known()}")
    suffix = Path(path).suffix.lower()
    for f in FORMATS.values():
        if suffix in f.extensions:
            return f
    what = f"extension {suffix!r}" if suffix else "no extension"
    raise CaptureError(path, f"unknown capture format ({what}); known formats: {_known()}")


def read_capture(path: str | Path, format: str | None = None) -> Capture | WeightCapture:
    """Read a capture file in any known format, chosen by extension or ``format``, with ``source`` set to it.

    Marker files give a :class:`Capture`; Live Link Face and ARKit weight CSVs a :class:`WeightCapture`.
    """
    p = Path(path)
    if not p.exists():
        raise CaptureError(path, "no such file")
    if p.is_dir():
        raise CaptureError(path, "is a directory, not a capture file")
    fmt = format_for(path, format)
    capture = fmt.read(path)
    capture.source = str(path)
    return capture


def write_capture(capture: Capture | WeightCapture, path: str | Path, format: str | None = None) -> None:
    """Write a capture in the format chosen by the extension of ``path`` or by ``format``.

    A :class:`WeightCapture` is written as Live Link Face CSV (``livelinkface``, or any ``.csv``).
    """
    fmt = format_for(path, format)
    if fmt.write is None:
        raise CaptureError(path, f"the {fmt.name} format cannot be written")
    if isinstance(capture, WeightCapture):
        if fmt.name in ("csv", "livelinkface"):
            livelinkface.write(capture, path)
            return
        raise CaptureError(
            path,
            f"the {fmt.name} format holds marker positions, not blendshape weights; "
            "write a weight capture as livelinkface (.csv)",
        )
    fmt.write(capture, path)


__all__ = [
    "FORMATS",
    "Capture",
    "CaptureError",
    "Format",
    "WeightCapture",
    "format_for",
    "read_capture",
    "write_capture",
]
