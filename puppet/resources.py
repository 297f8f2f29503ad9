"""The shipped mappings, device profiles, default capture and faces, found as package resources.

Everything shipped is loaded with :mod:`importlib.resources` from :mod:`puppet.shipped` (mappings and data)
and ``devices.profiles``, so an installed wheel, an editable install and a checkout behave alike. A shipped
file may be named without its folder or extension wherever a path is asked for: ``--mapping sim_default``,
``sim://sim_demo``, ``--face fox``. A path that exists always wins over a shipped name.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

DEFAULT_CAPTURE = "livelinkface_sentien.csv"
"""The embedded default: a real performance (Live Link Face, ARKit weights), played on the shipped head."""
SYNTHETIC_CAPTURE = "synthetic_capture.trc"
"""The synthetic 39-marker speech capture (``facepuppet synth``), for the paper's marker face and the tests."""
FOX_FACE = "fox.npz"

KINDS: dict[str, tuple[str, tuple[str, ...]]] = {
    "mapping": ("mappings", (".toml",)),
    "script": ("mappings", (".toml",)),
    "face": ("data", (".npz",)),
    "model": ("data", (".npz",)),
    "capture": ("data", (".trc", ".c3d", ".csv", ".txt")),
    "mesh": ("data", (".obj",)),
    "landmarks": ("data", (".json",)),
}
"""What each kind of shipped file is: its folder in :mod:`puppet.shipped` and the extensions it may leave out."""


def _folder(name: str) -> Path:
    """A shipped folder (``mappings`` or ``data``) as a real path (facepuppet is always installed unzipped)."""
    return Path(str(files("puppet.shipped").joinpath(name)))


def mappings_dir() -> Path:
    """The shipped mappings (one per controller profile, the keyboard, the simulation)."""
    return _folder("mappings")


def data_dir() -> Path:
    """The shipped data: the default capture and the faces."""
    return _folder("data")


def data_path(name: str) -> Path:
    """A shipped data file by name (it may not exist; callers report that)."""
    return data_dir() / name


def default_capture_path() -> Path:
    """The embedded default capture: a real performance on the shipped head."""
    return data_path(DEFAULT_CAPTURE)


def synthetic_capture_path() -> Path:
    """The synthetic 39-marker capture of the paper's layout (the marker face's model and the fox come from it)."""
    return data_path(SYNTHETIC_CAPTURE)


def profiles_dir(kind: str) -> Path:
    """The shipped device profiles of one kind (``midi`` or ``hid``)."""
    return Path(str(files("devices").joinpath("profiles", kind)))


def shipped(kind: str, name: str) -> Path | None:
    """The shipped file of ``kind`` (see :data:`KINDS`) that ``name`` means, without its folder or extension
    (``sim_default``, ``fox``), or None when nothing shipped has that name."""
    folder, suffixes = KINDS[kind]
    if not name or "/" in name or "\\" in name or name.startswith("."):
        return None
    base = _folder(folder)
    for candidate in (name, *(name + s for s in suffixes)):
        p = base / candidate
        if p.suffix in suffixes and p.is_file():
            return p
    return None


_MARKS = {"mapping": "[[map]]", "script": "[[control]]"}
"""Mappings and simulation scripts share a folder; each kind is told by the table it is made of."""


def _is_kind(kind: str, path: Path) -> bool:
    mark = _MARKS.get(kind)
    return mark is None or mark in path.read_text(encoding="utf-8", errors="replace")


def shipped_names(kind: str) -> list[str]:
    """The names of every shipped file of ``kind``, without extension (for error messages and help)."""
    folder, suffixes = KINDS[kind]
    files_ = [p for p in _folder(folder).iterdir() if p.suffix in suffixes and p.is_file()]
    return sorted(p.stem for p in files_ if _is_kind(kind, p))


def resolve(kind: str, text: str | Path) -> Path:
    """The file a user's ``text`` names: the path itself when it exists, else the shipped file of that name,
    else the path as given (so the reader reports it missing, with its own message)."""
    path = Path(text)
    if path.exists():
        return path
    found = shipped(kind, str(text))
    return found if found is not None else path
