"""OpenFace 2.0 FeatureExtraction CSV files: the 68 3D facial landmarks (``X_i, Y_i, Z_i`` in mm) over time.

OpenFace tracks a face in ordinary video, so its output lets a performer drive the puppet without markers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from puppet.capture.capture import Capture, CaptureError
from puppet.capture.formats.text import (
    DEFAULT_RATE,
    CsvTable,
    format_float,
    make_capture,
    parse_floats,
    rate_from_times,
)

# Only the 3D landmark columns are used; frames where tracking failed (``success`` 0) become NaN. Markers are
# named OF0..OF67 and the rate comes from the ``timestamp`` column. OpenFace writes ", " between fields (header
# included); that and plain commas are both accepted.

N_LANDMARKS = 68
_REQUIRED = ("frame", "timestamp", "confidence", "success", "X_0", "Y_0", "Z_0")


def is_openface_header(cells: list[str]) -> bool:
    """True when a CSV header (cells stripped of spaces) is an OpenFace FeatureExtraction header."""
    present = {c.strip() for c in cells}
    return all(k in present for k in _REQUIRED)


def read(path: str | Path, table: CsvTable | None = None) -> Capture:
    """Read an OpenFace CSV's 3D landmarks into a Capture (mm; failed frames NaN; extra faces dropped); ``table``
    is the file already opened by the CSV sniffer."""
    table = table or CsvTable(path)
    cells = table.cells
    if not is_openface_header(cells):
        raise CaptureError(path, "not an OpenFace CSV (needs frame, timestamp, confidence, success, X_0..Z_67)", 1)
    index = {c: i for i, c in enumerate(cells)}
    missing = [f"{a}_{i}" for i in range(N_LANDMARKS) for a in "XYZ" if f"{a}_{i}" not in index]
    if missing:
        raise CaptureError(path, f"OpenFace header lacks 3D landmark columns: {', '.join(missing[:6])}", 1)
    coord_cols = [index[f"{a}_{i}"] for i in range(N_LANDMARKS) for a in "XYZ"]
    face_col = index.get("face_id")
    wanted = [index["frame"], index["timestamp"], index["confidence"], index["success"]]
    if face_col is not None:
        wanted.append(face_col)
    wanted += coord_cols
    width = len(cells)

    rows = [parse_floats([fields[j] for j in wanted], path, line) for line, fields in table.rows(width)]
    if not rows:
        raise CaptureError(path, "no frames")

    body = np.array(rows, dtype=np.float64)
    meta: dict = {}
    warnings: list[str] = []
    coords_at = 4
    if face_col is not None:
        coords_at = 5
        faces = body[:, 4]
        first_face = np.nanmin(faces) if np.isfinite(faces).any() else 0.0
        keep = faces == first_face
        if not keep.all():
            warnings.append(
                f"several faces tracked; kept face_id {first_face:g}, dropped {int((~keep).sum())} rows"
            )
            body = body[keep]
    success = body[:, 3]
    frames = body[:, coords_at:].reshape(len(body), N_LANDMARKS, 3).copy()
    frames[~(success > 0)] = np.nan
    times = body[:, 1]
    rate = rate_from_times(times)
    if rate is None:
        rate = DEFAULT_RATE
        meta["rate_assumed"] = True
    start_time = float(times[0]) if np.isfinite(times[0]) else 0.0
    meta["confidence"] = body[:, 2].copy()
    meta["openface_frame"] = body[:, 0].copy()
    if warnings:
        meta["warnings"] = warnings
    return make_capture(
        path,
        frames=frames,
        names=[f"OF{i}" for i in range(N_LANDMARKS)],
        rate=rate,
        units="mm",
        start_time=start_time,
        meta=meta,
    )


def write(capture: Capture, path: str | Path) -> None:
    """Write a minimal OpenFace-shaped CSV (frame, face_id, timestamp, confidence, success, X/Y/Z columns).

    The capture must have 68 markers; a frame with any marker missing is written with success 0.
    """
    if capture.n_markers != N_LANDMARKS:
        raise CaptureError(
            path, f"OpenFace files hold {N_LANDMARKS} landmarks, this capture has {capture.n_markers}"
        )
    header = ["frame", "face_id", "timestamp", "confidence", "success"]
    header += [f"{a}_{i}" for a in "XYZ" for i in range(N_LANDMARKS)]
    ok = ~capture.missing.any(axis=1)
    xyz = np.where(ok[:, None, None], capture.frames, 0.0)
    times = capture.times.tolist()
    lines = [", ".join(header)]
    for i in range(capture.n_frames):
        coords = xyz[i].T.reshape(-1).tolist()  # X_0..X_67, Y_0..Y_67, Z_0..Z_67
        lead = [str(i + 1), "0", format_float(times[i]), "0.98" if ok[i] else "0", "1" if ok[i] else "0"]
        lines.append(", ".join(lead + [repr(v) for v in coords]))
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
