"""The take's marker trajectories, reconstructed through the face model, as TRC or C3D: back into mocap tools."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from puppet.capture.capture import Capture
from puppet.export.sampling import check_model, frames_at
from puppet.face.model import FaceModel
from puppet.progress import progress as progress_bar
from puppet.takes.take import Take


def take_capture(take: Take, model: FaceModel) -> Capture:
    """The take's marker trajectories as a Capture: each frame reconstructed in float64 through ``model``, with
    the model's marker names and units, at the take's rate (sampled at that rate when its times are off the
    grid, since TRC and C3D store a fixed rate). A model of a rig's head writes the paper's 39 markers sampled
    on the head (its marker vertices) in millimetres, not every vertex."""
    check_model(take, model)
    if take.n_frames == 0:
        raise ValueError("the take has no frames")
    times, coeffs, rate = frames_at(take, None)
    frames = model.reconstruct(coeffs.astype(np.float64), dtype=np.float64).reshape(len(coeffs), -1, 3)
    units = str(model.metadata.get("units") or "mm")
    names = model.names
    markers = (model.metadata.get("rig") or {}).get("markers") or {}
    if markers:
        names = list(markers)
        frames = frames[:, [int(markers[n]) for n in names]]
        if units == "cm":
            frames, units = frames * 10.0, "mm"
    meta = {"slate": take.slate, "model_sha256": model.hash()}
    return Capture(frames, names, rate, units=units, start_time=float(times[0]), meta=meta)


def write_markers(take: Take, path: str | Path, model: FaceModel, progress: bool = False) -> Path:
    """Write the take's reconstructed marker trajectories as TRC or C3D (by the extension of ``path``)."""
    from puppet.capture.formats import write_capture

    path = Path(path)
    with progress_bar(2, f"{path.name} (reconstructing)", enabled=progress, verb="exporting") as bar:
        capture = take_capture(take, model)
        bar.advance()
        bar.stage(f"{path.name} (writing)")
        write_capture(capture, path)
        bar.stage(path.name)
    return path
