"""C3D binary motion capture files (``.c3d``), read and written through the pure Python ``c3d`` package.

C3D is what most optical systems (Vicon, Qualisys, Motion Analysis) export natively, so it is the main way real
captures enter the studio.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import c3d as _c3d
import numpy as np

from puppet.capture.capture import Capture, CaptureError
from puppet.capture.formats.text import make_capture
from puppet.errors import name_list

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
    return _named(labels, n_points, warn)


def _read_ezc3d(path: str | Path) -> tuple | None:
    """(frames, labels, rate, units, first frame) from ezc3d, or None where it refuses the file."""
    try:
        import ezc3d
    except ImportError:  # pragma: no cover - a dependency, but a broken install must not stop the fallbacks
        return None
    try:
        c = ezc3d.c3d(str(path))
        pts = np.asarray(c["data"]["points"], dtype=np.float64)
        point = c["parameters"].get("POINT", {})
        labels = [str(x).strip() for x in point.get("LABELS", {}).get("value", [])]
        for more in ("LABELS2", "LABELS3", "LABELS4"):
            labels += [str(x).strip() for x in point.get(more, {}).get("value", [])]
        units = point.get("UNITS", {}).get("value", [])
        rate = float(c["header"]["points"]["frame_rate"])
        first = int(c["header"]["points"]["first_frame"]) + 1  # ezc3d counts from 0, C3D from 1
    except Exception:  # noqa: BLE001 - ezc3d raises RuntimeError and more on what it cannot read
        return None
    frames = np.ascontiguousarray(pts[:3].transpose(2, 1, 0))
    return frames, labels, rate, (str(units[0]).strip() if len(units) else ""), first


def _read_c3d_package(handle) -> tuple:
    """(frames, labels, rate, units, first frame, warnings) from the ``c3d`` package; raises where it refuses."""
    warn: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        reader = _c3d.Reader(handle)
        lost = [p for p in ("POINT:USED", "POINT:SCALE", "POINT:RATE") if reader.get(p) is None]
        if lost:
            raise ValueError(f"required parameter {lost[0]} missing")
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
    if not chunks or len(chunks) < expected:
        raise ValueError(f"{len(chunks)} of {expected} frames")
    for w in caught:
        text = " ".join(str(w.message).split())
        if "No analog data" not in text:
            warn.append(text)
    return np.stack(chunks), names, rate, units, first, warn


def _named(labels: list[str], n_points: int, warn: list[str]) -> list[str]:
    """Point names: the labels, ``P<n>`` for points without one, duplicates numbered."""
    labels = [str(x).strip().strip("\x00").strip() for x in labels][:n_points]
    if len(labels) < n_points:
        warn.append(f"POINT:LABELS names {len(labels)} of {n_points} points; the rest are named P<n>")
        labels += [""] * (n_points - len(labels))
    seen: set[str] = set()
    out, renamed = [], []
    for i, label in enumerate(labels):
        name = label or f"P{i + 1}"
        if name in seen:
            k = 2
            while f"{name}_{k}" in seen:
                k += 1
            name = f"{name}_{k}"
            renamed.append(name)
        seen.add(name)
        out.append(name)
    if renamed:
        warn.append(f"{len(renamed)} duplicate point labels numbered ({name_list(renamed)})")
    return out


def _agrees(frames: np.ndarray, raw) -> bool:
    """Whether a library's points are the header decoder's (when it decoded the file): the same shape, the
    same missing points, the same values to a part in 10^5. Where they differ the file is not what the library
    took it for (scrambled parameters), and the decoder's reading, from the header, is used."""
    if not frames.size:
        return False
    if raw is None:
        return True
    ref = raw.frames
    if frames.shape != ref.shape or not np.array_equal(np.isnan(frames), np.isnan(ref)):
        return False
    ok = ~np.isnan(ref)
    scale = max(float(np.abs(ref[ok]).max()) if ok.any() else 1.0, 1e-9)
    return bool(np.all(np.abs(frames[ok] - ref[ok]) <= 1e-5 * scale + 1e-9))


def read(path: str | Path) -> Capture:
    """Read a C3D file's 3D points into a Capture (rate from the header, units from POINT:UNITS).

    Three readers, in turn: ezc3d (maintained, compiled), the ``c3d`` package, and this project's tolerant
    decoder of the header and parameters (:mod:`puppet.capture.formats.c3d_raw`), which trusts the header's
    counts, scale and rate where the parameters are missing or disagree and reads the frames the file holds. A
    reader's result is taken when it agrees with the header on the points and frames; ``meta["warnings"]`` says
    what was inconsistent and ``meta["c3d_reader"]`` which reader read it. Only a file none can decode is an error.
    """
    from puppet.capture.formats.c3d_raw import C3DFormatError, decode
    from puppet.errors import read_user_bytes

    data = read_user_bytes(path, "capture", error=lambda message, line: CaptureError(path, message))
    try:
        raw = decode(data)
        raw_error = None
    except C3DFormatError as exc:
        raw, raw_error = None, str(exc)
    except Exception as exc:  # noqa: BLE001 - a file malformed past what the decoder checks
        raw, raw_error = None, f"corrupt C3D file ({type(exc).__name__}: {exc})"
    if raw is None and raw_error and ("no 3D points" in raw_error or "not a C3D file" in raw_error):
        raise CaptureError(path, raw_error)
    warn: list[str] = []
    used = "ezc3d"
    # ezc3d only on a file whose structure the decoder found whole: on a truncated one it can hang
    whole = raw is not None and not any("the file holds" in w for w in raw.warnings)
    got = _read_ezc3d(path) if whole else None
    if got is not None and _agrees(got[0], raw):
        frames, labels, rate, units, first = got
    else:
        try:
            frames, labels, rate, units, first, warn = _read_c3d_package(io.BytesIO(data))  # the bytes read once
            used = "c3d"
            if not _agrees(frames, raw):
                raise ValueError("disagrees with the header")
        except Exception:  # noqa: BLE001 - the package raises many kinds on what it cannot read
            if raw is None:
                raise CaptureError(path, raw_error or "not a C3D file any reader can decode") from None
            frames, labels, rate, units, first, warn = (
                raw.frames, raw.labels, raw.rate, raw.units, raw.first_frame, list(raw.warnings)
            )  # fmt: skip
            used = "header"
    if not (np.isfinite(rate) and rate > 0) and raw is not None:
        rate = raw.rate
    n_points = frames.shape[1]
    if n_points == 0:
        raise CaptureError(path, "no 3D points in this C3D file")
    if frames.shape[0] == 0:
        raise CaptureError(path, "no frames")
    names = _named(labels, n_points, warn)
    units = units.strip("\x00 ")
    meta: dict = {"c3d_first_frame": first, "c3d_reader": used}
    if not units:
        units = "mm"
        meta["units_assumed"] = True
    if warn:
        meta["warnings"] = warn
    return make_capture(
        path, frames=frames, names=names, rate=float(rate), units=units, start_time=(first - 1) / rate, meta=meta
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
