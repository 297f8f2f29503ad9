"""A cache of fitted face models, so the studio opens on a capture it has fitted before in a fraction of a second.

Fitting the embedded real performance (reading 1,628 frames of ARKit weights, the head's geometry, the PCA) takes
about a second; the result depends only on the capture file's bytes and on the code that fits it. So the model,
the capture's coefficients, its rate and its head rotations are kept in ``$FACEPUPPET_CACHE`` (default
``$XDG_CACHE_HOME/facepuppet`` or ``~/.cache/facepuppet``), under a key made of the file's SHA-256, the format
asked for and a fingerprint of the fitting code. ``FACEPUPPET_CACHE=off`` turns it off. A cache entry that cannot
be read is ignored (and fitted again); one that cannot be written is skipped: the cache never stops a session.
"""

from __future__ import annotations

import functools
import hashlib
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from puppet.diskcache import cache_dir, code_digest
from puppet.face.model import FaceModel

__all__ = ["cache_dir", "cached_face", "cached_fit"]

SCHEMA = 1
"""Bumped when what an entry holds changes."""

_FIT_CODE = (
    "puppet/face/fit.py",
    "puppet/face/model.py",
    "puppet/face/rig.py",
    "puppet/capture/arkit.py",
    "puppet/capture/clean.py",
    "puppet/capture/formats/livelinkface.py",
    "puppet/capture/formats/text.py",
    "puppet/live/stage.py",
    "puppet/face/faces.py",
    "puppet/face/rig_fox.py",
    "puppet/face/fox.py",
)


@functools.lru_cache(maxsize=1)
def _fingerprint() -> str:
    """A digest of the code that fits a model and of the shipped rig it fits on: any change fits again (worked
    out once a process: the code does not change under a running program)."""
    h = hashlib.sha256(f"schema {SCHEMA}|{code_digest(*_FIT_CODE)}".encode())
    from puppet.resources import data_path

    rig = data_path("ict_head.npz")
    if rig.is_file():
        st = rig.stat()
        h.update(f"{st.st_size}:{st.st_mtime_ns}".encode())
    return h.hexdigest()[:16]


def _key(path: Path, capture_format: str | None) -> str:
    h = hashlib.sha256(path.read_bytes())
    h.update(f"|{capture_format or ''}|{_fingerprint()}".encode())
    return h.hexdigest()[:32]


def cached_fit(
    path: Path,
    capture_format: str | None,
    fit: Callable[[], tuple[FaceModel, np.ndarray, float, np.ndarray | None]],
) -> tuple[FaceModel, np.ndarray, float, np.ndarray | None]:
    """``fit()``'s (model, coefficients, rate, head rotations or None) for the capture at ``path``: from the
    cache when this file was fitted before by the same code, else fitted now and kept for next time."""
    folder = cache_dir()
    if folder is None:
        return fit()
    try:
        key = _key(Path(path), capture_format)
    except OSError:
        return fit()
    model_file, extra_file = folder / f"{key}.model.npz", folder / f"{key}.scores.npz"
    try:
        if model_file.is_file() and extra_file.is_file():
            fm = FaceModel.load(model_file)
            with np.load(extra_file, allow_pickle=False) as data:
                scores = np.asarray(data["scores"], dtype=np.float32)
                rate = float(data["rate"])
                head = np.asarray(data["head"]) if "head" in data.files else None
            if scores.ndim == 2 and scores.shape[1] == fm.k:
                return fm, scores, rate, head
    except Exception:  # noqa: BLE001 - a damaged entry is fitted again, never fatal
        pass
    fm, scores, rate, head = fit()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp_model = folder / f"{key}.{os.getpid()}.model.tmp.npz"
        tmp_extra = folder / f"{key}.{os.getpid()}.scores.tmp.npz"
        fm.save(tmp_model)
        extra = {"scores": np.asarray(scores, dtype=np.float32), "rate": np.array(rate)}
        if head is not None:
            extra["head"] = np.asarray(head, dtype=np.float64)
        np.savez(tmp_extra, **extra)
        os.replace(tmp_extra, extra_file)
        os.replace(tmp_model, model_file)
    except Exception:  # noqa: BLE001 - a read-only or full disk costs the next start a fit, nothing more
        pass
    return fm, scores, rate, head


def cached_face(model: FaceModel, build: Callable[[], FaceModel]) -> FaceModel:
    """``build()``'s new face for ``model`` (the default fox, made from the model and the rig in about a second):
    from the cache when it was made before for this model by the same code, else made now and kept."""
    folder = cache_dir()
    if folder is None:
        return build()
    try:
        key = hashlib.sha256(f"face|{model.hash()}|{_fingerprint()}".encode()).hexdigest()[:32]
    except OSError:
        return build()
    path = folder / f"{key}.face.npz"
    try:
        if path.is_file():
            return FaceModel.load(path, what="face")
    except Exception:  # noqa: BLE001 - a damaged entry is made again
        pass
    face = build()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f"{key}.{os.getpid()}.face.tmp.npz"
        face.save(tmp)
        os.replace(tmp, path)
    except Exception:  # noqa: BLE001 - an unwritable cache costs the next start the build
        pass
    return face
