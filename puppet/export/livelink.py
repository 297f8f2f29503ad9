"""The take as a Live Link Face CSV: 52 ARKit weights a frame, which Unreal's and MotionBuilder's importers read.

A take on a model with a rig (the default head) has rig weights for every frame (``FaceModel.rig_weights``:
``rig_mean + c @ rig_components`` clipped to [0, 1]); they are folded into ARKit's 52 shapes
(:func:`puppet.capture.arkit.arkit_from_rig`) and written in the Live Link Face app's layout by
:func:`puppet.capture.formats.livelinkface.write`: ``Timecode,BlendshapeCount,EyeBlinkLeft,...,TongueOut``, then
the head and eye rotations, zeros here, since a take has none.

Timecodes. Unreal's Live Link Face importer infers the timecode's frame base from the file alone: 60 when some
frame field exceeds 30, else 30. So a take at 30 Hz or less is written on a 30 base and a faster one on a 60 base
(sub-frames where the rate is not a divisor of the base: 24 Hz is ``00:00:00:01.250``), and the importer's times
are the take's. A take under a second is written on a 60 base, which this project's reader assumes when no second
boundary shows (Unreal reads it right once the take is longer than half a second).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from puppet.capture.weights import WeightCapture
from puppet.errors import UsageError
from puppet.export.sampling import check_model, frames_at
from puppet.face.model import FaceModel
from puppet.progress import progress as progress_bar
from puppet.takes.take import Take


def timecode_base(rate: float, duration: float) -> int:
    """The timecode frame base to write a take of ``rate`` Hz lasting ``duration`` seconds on: 30 for 30 Hz and
    slower takes of a second or more, else 60 (the two bases Unreal's importer tells apart)."""
    return 30 if rate <= 30.0 + 1e-9 and duration >= 1.0 else 60


def take_weights(take: Take, model: FaceModel) -> WeightCapture:
    """The take as rig weights on the take's frame grid (a take off its grid is sampled at its rate): a
    :class:`WeightCapture` named by the rig's shapes, ready for the Live Link Face writer. A model with no rig has
    no such weights: a one-line :class:`UsageError` says what to do instead."""
    check_model(take, model)
    if not model.has_rig:
        raise UsageError(
            "the take's face model has no rig, so it has no ARKit weights to write as Live Link Face",
            fix="record the take on a model fitted from an ARKit capture (the default head), or export its "
            "coefficients (--to take.csv), markers (.trc, .c3d) or a .glb instead",
        )
    if take.n_frames == 0:
        raise ValueError("the take has no frames")
    times, coeffs, rate = frames_at(take, None)
    weights = model.rig_weights(np.asarray(coeffs, dtype=np.float64))
    duration = (len(times) - 1) / rate
    return WeightCapture(
        weights=weights,
        names=model.rig_names,
        rate=rate,
        times=np.asarray(times, dtype=np.float64) - float(times[0]),
        source=take.slate or None,
        meta={"timecode_rate": timecode_base(rate, duration)},
    )


def write_livelinkface(take: Take, path: str | Path, model: FaceModel, progress: bool = False) -> Path:
    """Write the take as a Live Link Face CSV (see the module docstring) for Unreal's and MotionBuilder's Live Link
    Face importers: the take's ARKit weights, computed through the model's rig, on timecodes at its rate."""
    from puppet.capture.formats import livelinkface

    path = Path(path)
    capture = take_weights(take, model)
    with progress_bar(1, path.name, enabled=progress, verb="exporting") as bar:
        livelinkface.write(capture, path, base=int(capture.meta["timecode_rate"]))
        bar.advance()
    return path
