"""Where the embedded default face and capture live, in a source checkout or an installed copy."""

from __future__ import annotations

import sys
from pathlib import Path

DEFAULT_CAPTURE = "default_capture.trc"


def data_dir() -> Path:
    """The folder holding the shipped data: the checkout's ``data/`` or ``<prefix>/share/facepuppet``."""
    here = Path(__file__).resolve().parent.parent / "data"
    if (here / DEFAULT_CAPTURE).is_file():
        return here
    installed = Path(sys.prefix) / "share" / "facepuppet"
    if (installed / DEFAULT_CAPTURE).is_file():
        return installed
    return here


def data_path(name: str) -> Path:
    """A shipped data file by name (it may not exist; callers report that)."""
    return data_dir() / name


def default_capture_path() -> Path:
    """The synthetic default capture (TRC, 39 markers, 15 fps)."""
    return data_path(DEFAULT_CAPTURE)
