"""The take's coefficients as CSV (``time,pc1,...,pck``), for spreadsheets and other tools."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from puppet.progress import progress as progress_bar
from puppet.takes.take import Take


def write_coeffs_csv(take: Take, path: str | Path, progress: bool = False) -> Path:
    """Write the take's coefficients as CSV, ``time,pc1,...,pck`` with one row a frame (``%.9g``, which keeps
    every float32 coefficient exactly), for spreadsheets and other tools."""
    path = Path(path)
    header = ",".join(["time"] + [f"pc{i + 1}" for i in range(take.k)])
    chunk = 4096
    with (
        open(path, "w", encoding="utf-8", newline="") as fh,
        progress_bar(take.n_frames, path.name, enabled=progress, verb="exporting") as bar,
    ):
        fh.write(header + "\n")
        for start in range(0, take.n_frames, chunk):
            stop = min(start + chunk, take.n_frames)
            rows = np.empty((stop - start, take.k + 1), dtype=np.float64)
            rows[:, 0] = take.times[start:stop]
            rows[:, 1:] = take.coeffs[start:stop]
            np.savetxt(fh, rows, fmt="%.9g", delimiter=",")
            bar.advance(stop - start)
    return path
