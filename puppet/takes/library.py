"""The take library: slate-named takes in one folder, crashed ones found and recovered.

A library is a folder of ``.take`` files (journals, see :mod:`puppet.journal`) named by slate,
``scene_shot_take`` such as ``s01_sh02_t003``, numbered on per scene and shot. A take that was never closed
(the recorder crashed or was killed) is *unfinished*; :meth:`TakeLibrary.unfinished` lists those (not the ones
being recorded right now) so the studio can offer to recover them. :func:`record` runs an engine at its fixed
rate and journals every frame and event as it goes, the same loop for the command line and the benchmark.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from puppet.takes.journal import (
    JournalError,
    JournalWriter,
    is_complete,
    is_recording,
    read_header,
    recover_journal,
)
from puppet.takes.take import Take

TAKE_SUFFIX = ".take"
SLATE = re.compile(r"^(?P<prefix>[A-Za-z0-9][A-Za-z0-9.-]*_[A-Za-z0-9.-]+)_t(?P<take>\d+)$")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def _part(value: int | str, letter: str, what: str) -> str:
    """``1`` or ``"1"`` or ``"s01"`` -> ``s01`` (for a scene); other names are kept if they are file-safe."""
    text = str(value).strip()
    m = re.fullmatch(rf"(?:{letter})?(\d+)", text, flags=re.IGNORECASE)
    if m:
        return f"{letter}{int(m.group(1)):02d}"
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9.-]*", text):
        raise ValueError(f"{what} {value!r}: use a number or letters, digits, '.' and '-'")
    return text


@dataclass(frozen=True)
class TakeInfo:
    """One take in a library: its slate, file, state (``complete``, ``unfinished`` or ``recording``), and its
    header metadata (None when the header cannot be read)."""

    slate: str
    path: Path
    state: str
    metadata: dict | None = field(default=None, compare=False)


class TakeLibrary:
    """A folder of slate-named takes (created on first use)."""

    def __init__(self, folder: str | Path = "takes") -> None:
        self.folder = Path(folder)

    def _files(self) -> list[Path]:
        if not self.folder.is_dir():
            return []
        return sorted(p for p in self.folder.iterdir() if p.suffix == TAKE_SUFFIX and p.is_file())

    def path_for(self, slate: str) -> Path:
        """The file of the take named ``slate`` (which need not exist yet)."""
        if not _NAME.match(slate) or slate.endswith(TAKE_SUFFIX):
            raise ValueError(f"slate {slate!r}: use letters, digits, '_', '.' and '-' (e.g. s01_sh02_t003)")
        return self.folder / f"{slate}{TAKE_SUFFIX}"

    def next_slate(self, scene: int | str = 1, shot: int | str = 1) -> str:
        """The next free slate for a scene and shot: one more than the highest take number there, from 1."""
        prefix = f"{_part(scene, 's', 'scene')}_{_part(shot, 'sh', 'shot')}"
        numbers = [0]
        for p in self._files():
            m = SLATE.match(p.stem)
            if m and m.group("prefix") == prefix:
                numbers.append(int(m.group("take")))
        return f"{prefix}_t{max(numbers) + 1:03d}"

    def create(
        self, metadata: dict, k: int, scene: int | str = 1, shot: int | str = 1, slate: str | None = None, **kw
    ) -> JournalWriter:
        """Start a new take's journal under the next free slate (or ``slate``); two recorders starting at once
        get different numbers. ``metadata["slate"]`` is set to the slate used."""
        self.folder.mkdir(parents=True, exist_ok=True)
        for _ in range(100):
            name = slate or self.next_slate(scene, shot)
            try:
                return JournalWriter(self.path_for(name), {**metadata, "slate": name}, k, **kw)
            except FileExistsError:
                if slate is not None:
                    raise
        raise FileExistsError(f"{self.folder}: no free slate for scene {scene} shot {shot}")

    def list(self) -> list[TakeInfo]:
        """Every take in the folder, by slate, with its state and header metadata."""
        out = []
        for p in self._files():
            state = "complete" if is_complete(p) else ("recording" if is_recording(p) else "unfinished")
            try:
                meta = read_header(p).get("metadata")
            except (JournalError, OSError, ValueError):
                meta = None
            out.append(TakeInfo(p.stem, p, state, meta))
        return out

    def unfinished(self) -> list[Path]:
        """Takes that were never closed and that no recorder holds now: crashed takes, to offer to recover."""
        return [p for p in self._files() if not is_complete(p) and not is_recording(p)]

    def recover(self, path_or_slate: str | Path) -> Take:
        """Finish a crashed take in place, keeping every valid frame bit for bit; the returned take's
        ``metadata["recovery"]`` says how many frames and events came back and what was dropped."""
        p = Path(path_or_slate)
        if not p.exists() and _NAME.match(str(path_or_slate)):
            p = self.path_for(str(path_or_slate))
        take, _ = recover_journal(p)
        return take


def take_metadata(
    model,
    mapping,
    devices: Sequence[str],
    rate: float,
    slate: str = "",
    notes: str = "",
    device_names: Sequence[str] | None = None,
) -> dict:
    """The metadata a recorded take carries: the face model's hash, the mapping (its file, name, text and
    SHA-256, so the take can be re-run), the devices, the frame rate, the slate and notes."""
    text = None
    if getattr(mapping, "source", None):
        try:
            text = Path(mapping.source).read_text(encoding="utf-8")
        except OSError:
            text = None
    names = list(device_names or [])
    return {
        "model_sha256": model.hash(),
        "k": int(model.k),
        "mapping": {
            "path": getattr(mapping, "source", None),
            "name": getattr(mapping, "name", ""),
            "sha256": hashlib.sha256(text.encode("utf-8")).hexdigest() if text is not None else None,
            "text": text,
        },
        "devices": [{"spec": s, "name": names[i] if i < len(names) else None} for i, s in enumerate(devices)],
        "rate": float(rate),
        "slate": slate,
        "notes": notes,
    }
