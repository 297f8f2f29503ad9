"""``facepuppet learn``: find the control a performer moves next, and write it into a mapping file.

The control that moves is the one whose value changes most from where it was first seen (a button press counts
at once); its range and kind decide the entry's input range and whether it is a button.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from devices.events import STATUS

MOVE_THRESHOLD = 0.15
"""How far (in the control's normalised units) a continuous control must move to count as the one meant."""


@dataclass(frozen=True)
class Learned:
    """The control that moved, with what was seen of it."""

    device: str
    control: str
    kind: str
    lo: float
    hi: float


def detect_control(events, deadline: float, clock=time.monotonic) -> Learned | None:
    """Wait on ``events`` (an EventQueue) until ``deadline`` for a control that clearly moves."""
    first: dict[tuple[str, str], float] = {}
    span: dict[tuple[str, str], list[float]] = {}
    while clock() < deadline:
        ev = events.get(timeout=0.05)
        if ev is None or ev.control == STATUS:
            continue
        key = (ev.device, ev.control)
        if ev.kind in ("button", "relative"):
            if ev.kind == "relative" or ev.value >= 0.5:
                return Learned(ev.device, ev.control, ev.kind, 0.0, 1.0)
            continue
        first.setdefault(key, ev.value)
        lo_hi = span.setdefault(key, [ev.value, ev.value])
        lo_hi[0], lo_hi[1] = min(lo_hi[0], ev.value), max(lo_hi[1], ev.value)
        if abs(ev.value - first[key]) >= MOVE_THRESHOLD:
            return Learned(ev.device, ev.control, ev.kind, lo_hi[0], lo_hi[1])
    return None


def entry_text(found: Learned, target: str, device: str | None = None) -> str:
    """The ``[[map]]`` table for a learned control (an axis seen below zero gets a -1..1 input range)."""
    lines = ["[[map]]", f'control = "{found.control}"', f'target = "{target}"']
    if device:
        lines.append(f'device = "{found.device}"')
    if found.kind == "button":
        lines += [
            'button = "momentary"',
            "output = [0.0, 1.0]" if target.startswith("pose:") else "output = [0.0, 2.0]",
        ]
    else:
        lines.append("input = [-1.0, 1.0]" if found.lo < -0.05 else "input = [0.0, 1.0]")
        lines.append("output = [0.0, 1.0]" if target.startswith("pose:") else "output = [-3.0, 3.0]")
        lines.append("smoothing = { min_cutoff = 1.5, beta = 0.3 }")
    return "\n".join(lines) + "\n"


def append_entry(path: str | Path, found: Learned, target: str, device: str | None = None) -> str:
    """Add the learned entry to a mapping file (created with a version line if new), validating the result."""
    from puppet.errors import UsageError, read_user_text
    from puppet.live.mapping import parse_mapping

    path = Path(path)
    text = read_user_text(path, "mapping") if path.exists() else 'version = 1\nname = "learned"\n'
    if target.startswith("pose:") and "[poses]" not in text:
        raise UsageError(f"{path}: {target} needs a [poses] table defining {target[5:]}; add it first")
    entry = entry_text(found, target, device)
    new = text.rstrip("\n") + "\n\n" + entry
    parse_mapping(new, str(path))  # refuse to write a file that would not load
    path.write_text(new, encoding="utf-8")
    return entry
