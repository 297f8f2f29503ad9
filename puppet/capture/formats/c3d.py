"""C3D binary motion capture files (``.c3d``), read and written through the pure Python ``c3d`` package.

C3D is what most optical systems (Vicon, Qualisys, Motion Analysis) export natively, so it is the main way real
captures enter the studio.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import c3d as _c3d
import numpy as np

from puppet.capture.capture import Capture, CaptureError
from puppet.capture.formats.text import make_capture

# A point whose residual is negative is missing (NaN here). The writer stores float32 coordinates and marks NaN
# points with residual -1; the start time maps to the first frame number, (first - 1) / rate.


def _strings(param) -> list[str]:
    if param is None:
        return []
    return [str(s).strip() for s in np.ravel(param.string_array)]


def _labels(reader, n_points: int, warn: list[str]) -> list[str]:
    labels = _strings(reader.get("POINT:LABELS"))
    for extra in ("POINT:LABELS2", "POINT:LABELS3"):
        labels += _strings(reader.get(extra))
    labels = labels[:n_points]
    if len(labels) < n_points:
        warn.append(f"POINT:LABELS names {len(labels)} of {n_points} points; the rest are named P<n>")
        labels += [""] * (n_points - len(labels))
    seen: set[str] = set()
    out = []
    for i, label in enumerate(labels):
        name = label or f"P{i + 1}"
        if name in seen:
            k = 2
            while f"{name}_{k}" in seen:
                k += 1
            warn.append(f"duplicate point label {name!r} renamed {name}_{k}")
            name = f"{name}_{k}"
        seen.add(name)
        out.append(name)
    return out


def read(path: str | Path) -> Capture:
    """Read a C3D file's 3D points into a Capture (rate from the header, units from POINT:UNITS)."""
    try:
        handle = open(path, "rb")  # noqa: SIM115 - the with below closes it
    except FileNotFoundError:
        raise CaptureError(path, "no such file") from None
    except IsADirectoryError:
        raise CaptureError(path, "is a directory, not a capture file") from None
    except OSError as exc:
        raise CaptureError(path, f"cannot read: {exc.strerror or exc}") from None
    warn: list[str] = []
    with handle, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            reader = _c3d.Reader(handle)
            lost = [p for p in ("POINT:USED", "POINT:SCALE", "POINT:RATE") if reader.get(p) is None]
            if lost:
                raise CaptureError(path, f"corrupt C3D file: required parameter {lost[0]} missing")
            n_points = int(reader.point_used)
            expected = int(reader.frame_count)
            rate = float(reader.header.frame_rate)
            if not (np.isfinite(rate) and rate > 0):
                rate = float(reader.point_rate)
            units_param = reader.get("POINT:UNITS")
            units = units_param.string_value.strip() if units_param is not None else ""
            first = int(reader.first_frame)
            names = _labels(reader, n_points, warn)
            chunks = []
            for _, points, _analog in reader.read_frames(copy=False, analog_transform=False):
                xyz = points[:, :3].astype(np.float64)
                xyz[points[:, 3] < 0] = np.nan
                chunks.append(xyz)
        except CaptureError:
            raise
        except Exception as exc:  # the library raises many kinds on corrupt input
            raise CaptureError(path, f"corrupt or truncated C3D file ({type(exc).__name__}: {exc})") from None
    if n_points == 0:
        raise CaptureError(path, "no 3D points in this C3D file")
    if not chunks:
        if expected <= 0:
            raise CaptureError(path, "no frames")
        raise CaptureError(path, f"truncated C3D file: 0 of {expected} frames present")
    if len(chunks) < expected:
        raise CaptureError(path, f"truncated C3D file: {len(chunks)} of {expected} frames present")
    for w in caught:
        text = " ".join(str(w.message).split())
        if "No analog data" not in text:
            warn.append(text)
    frames = np.stack(chunks)
    meta: dict = {"c3d_first_frame": first}
    if not units:
        units = "mm"
        meta["units_assumed"] = True
    if warn:
        meta["warnings"] = warn
    return make_capture(
        path,
        frames=frames,
        names=names,
        rate=rate,
        units=units,
        start_time=(first - 1) / rate,
        meta=meta,
    )


def write(capture: Capture, path: str | Path) -> None:
    """Write a Capture as a float C3D file (Intel layout); NaN points get residual -1."""
    if capture.n_frames == 0:
        raise CaptureError(path, "cannot write a C3D file with no frames")
    writer = _c3d.Writer(point_rate=float(capture.rate), point_units=capture.units or "mm")
    writer.set_point_labels(list(capture.names))
    first = round(capture.start_time * capture.rate) + 1
    if first >= 1 and abs((first - 1) / capture.rate - capture.start_time) < 1e-9:
        writer.set_start_frame(first)
    missing = capture.missing
    xyz = np.nan_to_num(capture.frames.astype(np.float32), nan=0.0, posinf=0.0, neginf=0.0)
    analog = np.zeros((0, 0), dtype=np.float32)
    for i in range(capture.n_frames):
        points = np.zeros((capture.n_markers, 5), dtype=np.float32)
        points[:, :3] = xyz[i]
        points[missing[i], 3] = -1.0
        writer.add_frames((points, analog))
    with open(path, "wb") as fh, warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No analog data found")  # we write points only, on purpose
        writer.write(fh)
