"""A tolerant decoder of C3D point data from the file's own header and parameter section, in numpy.

The last of the C3D readers (:mod:`puppet.capture.formats.c3d` tries ezc3d, then the ``c3d`` package): real
capture software writes files that break the standard in small ways (no POINT:USED, a header scale that disagrees
with POINT:SCALE, a parameter frame count that disagrees with the data), and the sample sets exist so that readers
cope. This one trusts the header's counts, scale and rate where the parameters are missing or disagree, reads the
frames the file really holds, and says in ``warnings`` what it found inconsistent. Intel, DEC and MIPS (SGI) byte
orders. Pure parsing: it decodes bytes it is given and opens no file.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from puppet.errors import FacepuppetError

__all__ = ["C3DPoints", "decode"]

_INTEL, _DEC, _MIPS = 1, 2, 3


class C3DFormatError(FacepuppetError, ValueError):
    """The bytes are not a C3D file this decoder can read (the caller names the file)."""


@dataclass
class C3DPoints:
    """What :func:`decode` found: ``frames`` (N, M, 3) float64 with NaN for invalid points, the point ``labels``,
    the ``rate``, ``units``, the ``first_frame`` number and the ``warnings`` about inconsistencies."""

    frames: np.ndarray
    labels: list[str]
    rate: float
    units: str
    first_frame: int
    warnings: list[str] = field(default_factory=list)


def _s8(byte: int) -> int:
    """A byte as a signed 8-bit number."""
    return byte - 256 if byte > 127 else byte


def _dec_to_ieee(raw: np.ndarray) -> np.ndarray:
    """DEC (VAX F) floats, as little-endian uint32 words, to IEEE float32 values."""
    u = raw.astype(np.uint32)
    swapped = ((u & 0xFFFF) << 16) | (u >> 16)
    return (swapped.view(np.float32) / 4.0).astype(np.float32)


class _Bytes:
    def __init__(self, data: bytes, processor: int) -> None:
        self.data = data
        self.processor = processor
        self.order = ">" if processor == _MIPS else "<"

    def i16(self, offset: int) -> int:
        return int(np.frombuffer(self.data, self.order + "i2", 1, offset)[0])

    def u16(self, offset: int) -> int:
        return int(np.frombuffer(self.data, self.order + "u2", 1, offset)[0])

    def f32(self, offset: int, count: int = 1) -> np.ndarray:
        if self.processor == _DEC:
            return _dec_to_ieee(np.frombuffer(self.data, "<u4", count, offset))
        return np.frombuffer(self.data, self.order + "f4", count, offset).astype(np.float32)


def _parameters(b: _Bytes, start: int, n_blocks: int) -> dict[str, dict[str, object]]:
    """Every parameter as ``{GROUP: {NAME: value}}``: strings for character arrays, numpy arrays otherwise."""
    data = b.data
    end = min(len(data), start + 512 * max(n_blocks, 1))
    groups: dict[int, str] = {}
    params: list[tuple[int, str, object]] = []
    pos = start + 4
    while pos + 2 <= end:
        n = abs(_s8(data[pos]))
        gid = _s8(data[pos + 1])
        if n == 0 or pos + 2 + n + 2 > end:
            break
        name = data[pos + 2 : pos + 2 + n].decode("ascii", "replace").strip().upper()
        here = pos + 2 + n
        offset = b.i16(here)
        if gid < 0:
            groups[-gid] = name
        elif gid > 0 and here + 4 <= end:
            kind = _s8(data[here + 2])
            ndim = data[here + 3]
            dims = list(data[here + 4 : here + 4 + ndim])
            body = here + 4 + ndim
            count = int(np.prod(dims)) if dims else 1
            size = abs(kind)
            if size in (1, 2, 4) and body + count * size <= end:
                if kind == -1:
                    width = dims[0] if dims else 1
                    text = data[body : body + count].decode("latin-1")
                    value: object = [text[i : i + width].strip() for i in range(0, len(text), max(width, 1))]
                elif kind == 1:
                    value = np.frombuffer(data, np.int8, count, body).copy()
                elif kind == 2:
                    value = np.frombuffer(data, b.order + "i2", count, body).copy()
                else:
                    value = b.f32(body, count)
                params.append((gid, name, value))
        if offset <= 0:
            break
        pos = here + offset
    out: dict[str, dict[str, object]] = {}
    for gid, name, value in params:
        out.setdefault(groups.get(gid, f"GROUP{gid}"), {})[name] = value
    return out


def _scalar(params: dict, group: str, name: str) -> float | None:
    value = params.get(group, {}).get(name)
    if isinstance(value, np.ndarray) and value.size:
        return float(value.ravel()[0])
    return None


def decode(data: bytes) -> C3DPoints:
    """The 3D points of a C3D file's bytes (see the module docstring); C3DFormatError when it cannot."""
    if len(data) < 512:
        raise C3DFormatError(f"{len(data)} bytes: shorter than a C3D header (512)")
    param_block, key = data[0], data[1]
    if key != 0x50:
        raise C3DFormatError("not a C3D file (its second byte is not the C3D key 0x50)")
    pstart = (max(param_block, 1) - 1) * 512
    if pstart + 4 > len(data):
        raise C3DFormatError("truncated C3D file: its parameter section lies past the end")
    processor = data[pstart + 3] - 83
    warnings: list[str] = []
    if processor not in (_INTEL, _DEC, _MIPS):
        warnings.append(f"unknown processor type {data[pstart + 3]}; read as Intel")
        processor = _INTEL
    b = _Bytes(data, processor)
    n_points = b.u16(2)
    analog_words = b.u16(4)
    first, last = b.u16(6), b.u16(8)
    scale = float(b.f32(12)[0])
    data_block = b.u16(16)
    rate = float(b.f32(20)[0])
    params = _parameters(b, pstart, data[pstart + 2])
    point = params.get("POINT", {})
    used = _scalar(params, "POINT", "USED")
    if used is None:
        warnings.append(f"no POINT:USED parameter; the header's {n_points} points are used")
    elif int(used) != n_points:
        warnings.append(f"POINT:USED says {int(used)}, the header {n_points}; the header is used")
    p_scale = _scalar(params, "POINT", "SCALE")
    if p_scale is not None and not np.isclose(p_scale, scale, rtol=1e-4):
        warnings.append(f"the header's scale {scale:g} and POINT:SCALE {p_scale:g} disagree; the header's is used")
    p_rate = _scalar(params, "POINT", "RATE")
    if not (np.isfinite(rate) and rate > 0):
        rate = p_rate if p_rate and np.isfinite(p_rate) and p_rate > 0 else 0.0
    if not rate > 0:
        raise C3DFormatError("no frame rate in the C3D header or POINT:RATE")
    if n_points == 0:
        raise C3DFormatError("no 3D points in this C3D file")
    labels = list(point.get("LABELS", [])) if isinstance(point.get("LABELS"), list) else []
    for more in ("LABELS2", "LABELS3", "LABELS4"):
        if isinstance(point.get(more), list):
            labels += point[more]
    units_value = point.get("UNITS")
    units = units_value[0] if isinstance(units_value, list) and units_value else ""
    is_float = scale < 0
    size = 4 if is_float else 2
    frame_bytes = (4 * n_points + analog_words) * size
    start = (max(data_block, 1) - 1) * 512
    declared = max(last - first + 1, 0)
    p_frames = _scalar(params, "POINT", "FRAMES")
    if p_frames is not None and p_frames > 65535 and declared == 65535:
        declared = int(p_frames) if p_frames > 0 else int(p_frames) + 65536  # stored as a signed 16-bit count
    present = max((len(data) - start) // frame_bytes, 0) if frame_bytes else 0
    n = min(declared, present) if declared else present
    if declared and present < declared:
        warnings.append(f"the header says {declared} frames, the file holds {present}; those are read")
    if n == 0:
        raise C3DFormatError("truncated C3D file: no frame of point data in it")
    if is_float:
        if processor == _DEC:
            raw = _dec_to_ieee(np.frombuffer(data, "<u4", n * frame_bytes // 4, start))
        else:
            raw = np.frombuffer(data, b.order + "f4", n * frame_bytes // 4, start).astype(np.float32)
        block = raw.reshape(n, -1)[:, : 4 * n_points].reshape(n, n_points, 4).astype(np.float64)
        xyz, fourth = block[..., :3], block[..., 3]
    else:
        raw = np.frombuffer(data, b.order + "i2", n * frame_bytes // 2, start)
        block = raw.reshape(n, -1)[:, : 4 * n_points].reshape(n, n_points, 4)
        xyz, fourth = block[..., :3].astype(np.float64) * scale, block[..., 3].astype(np.float64)
    frames = xyz.copy()
    frames[(fourth < 0) | ~np.isfinite(frames).all(axis=2)] = np.nan
    return C3DPoints(frames, labels[:n_points], float(rate), units, int(first), warnings)
