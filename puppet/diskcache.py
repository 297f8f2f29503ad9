"""Arrays kept on disk between sessions: what takes a while to work out and depends only on its inputs and code.

The studio opens on the same faces every time; fitting their models, building their tangent operators and painting
their maps cost over a second together, so each is kept in ``$FACEPUPPET_CACHE`` (default
``$XDG_CACHE_HOME/facepuppet`` or ``~/.cache/facepuppet``) under a key made of its inputs' bytes and the source
of the code that makes it. ``FACEPUPPET_CACHE=off`` turns it off. An entry that cannot be read is made again; one
that cannot be written is skipped: the cache never stops a session and never changes a result.
"""

from __future__ import annotations

import functools
import hashlib
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

__all__ = ["cache_dir", "cached_arrays", "code_digest"]

SCHEMA = 1
"""Bumped when the way entries are stored changes."""


def cache_dir() -> Path | None:
    """Where the cache lives, or None when it is off."""
    env = os.environ.get("FACEPUPPET_CACHE")
    if env is not None and env.strip().lower() in ("", "0", "off", "no", "false"):
        return None
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "facepuppet"


@functools.lru_cache(maxsize=32)
def code_digest(*files: str) -> str:
    """A digest of source files named relative to the repository root (the package's parent), worked out once
    a process: the code does not change under a running program."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256(f"schema {SCHEMA}".encode())
    for rel in files:
        path = root / rel
        h.update(path.read_bytes() if path.is_file() else rel.encode())
    return h.hexdigest()[:16]


def _feed(h: hashlib._Hash, part: object) -> None:
    if isinstance(part, np.ndarray):
        a = np.ascontiguousarray(part)
        h.update(f"|{a.dtype.str}{a.shape}|".encode())
        h.update(a.tobytes())
    elif isinstance(part, bytes):
        h.update(b"|b")
        h.update(part)
    else:
        h.update(f"|{part!r}".encode())


def cached_arrays(
    kind: str, inputs: Sequence[object], code: Sequence[str], build: Callable[[], dict[str, np.ndarray]]
) -> dict[str, np.ndarray]:
    """``build()``'s named arrays for these ``inputs`` (arrays, bytes or values with an exact ``repr``): from
    the cache when the same inputs were built before by the same ``code`` (source files), else built now and
    kept. ``kind`` names the entry (a file name part, letters and underscores)."""
    folder = cache_dir()
    if folder is None:
        return build()
    try:
        h = hashlib.sha256(f"{kind}|{code_digest(*code)}".encode())
        for part in inputs:
            _feed(h, part)
        path = folder / f"{kind}.{h.hexdigest()[:32]}.npz"
        if path.is_file():
            with np.load(path, allow_pickle=False) as data:
                return {name: data[name] for name in data.files}
    except Exception:  # noqa: BLE001 - a damaged or unreadable entry is made again, never fatal
        pass
    out = build()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / f"{kind}.{os.getpid()}.tmp.npz"
        np.savez(tmp, **out)
        os.replace(tmp, path)
    except Exception:  # noqa: BLE001 - a read-only or full disk costs the next start the build, nothing more
        pass
    return out
