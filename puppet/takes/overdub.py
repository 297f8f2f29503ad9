"""Layered passes over a take: record only what the active mapping drives, keep the rest from the take underneath.

A puppeteer records the jaw first, the brows on the next pass, and so on. Each pass writes the components its
mapping drives, inside an optional punch range, onto the take's own frame times; the other components, and every
frame outside the punch range, keep their values bit for bit. Passes stack, so the last one can be undone exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from puppet.takes.take import Take


def overdub(base: Take, new: Take, mask: np.ndarray, punch: tuple[float, float] | None = None) -> Take:
    """``base`` with the ``mask`` components replaced by ``new``'s, on ``base``'s times, inside ``punch``.

    ``new`` is sampled at each base frame time by its nearest earlier frame (a take is piecewise constant between
    frames, as the engine produced it), and only where ``new`` covers that time. Frames of ``base`` outside
    ``punch`` (seconds, inclusive), or not covered by ``new``, and components outside ``mask`` are untouched.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != (base.k,):
        raise ValueError(f"mask has {mask.size} entries for a take of {base.k} components")
    if new.k != base.k:
        raise ValueError(f"the pass has {new.k} components, the take underneath {base.k}")
    out = base.copy()
    if new.n_frames == 0 or not mask.any():
        return out
    t = base.times
    covered = (t >= new.times[0] - 1e-9) & (t <= new.times[-1] + 1.0 / new.rate)
    if punch is not None:
        lo, hi = sorted(punch)
        covered &= (t >= lo - 1e-9) & (t <= hi + 1e-9)
    rows = np.flatnonzero(covered)
    if len(rows):
        src = np.clip(np.searchsorted(new.times, t[rows] + 1e-9, side="right") - 1, 0, new.n_frames - 1)
        cols = np.flatnonzero(mask)
        out.coeffs[np.ix_(rows, cols)] = new.coeffs[np.ix_(src, cols)]
    out.events = list(base.events) + list(new.events)
    passes = list(base.metadata.get("passes", []))
    passes.append(
        {
            "components": [f"pc{i + 1}" for i in np.flatnonzero(mask)],
            "punch": list(punch) if punch is not None else None,
            "frames": int(len(rows)),
            "mapping": new.metadata.get("mapping"),
        }
    )
    out.metadata["passes"] = passes
    return out


@dataclass
class PassStack:
    """A take and the passes recorded over it, newest last; :meth:`undo` drops the last pass exactly."""

    base: Take
    layers: list[Take] = field(default_factory=list)

    @property
    def current(self) -> Take:
        """The take as it stands after every pass."""
        return self.layers[-1] if self.layers else self.base

    def record(self, new: Take, mask: np.ndarray, punch: tuple[float, float] | None = None) -> Take:
        """Lay a pass over the current take and return the result."""
        self.layers.append(overdub(self.current, new, mask, punch))
        return self.current

    def undo(self) -> Take | None:
        """Drop the last pass; returns the take underneath (None when there was no pass to undo)."""
        if not self.layers:
            return None
        self.layers.pop()
        return self.current
