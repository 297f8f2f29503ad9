"""The 52 ARKit blendshapes: their spellings, and how they map onto the shipped rig's shapes and back.

A performance recorded on an iPhone (Live Link Face, or any app reading ``ARFaceAnchor.blendShapes``) names its
weights in one of a few spellings; everything here turns them into one (Live Link Face's) so a capture drives the
ICT head (``data/ict_head.npz``) whichever app wrote it. Pure: no I/O.

Sides. ARKit's ``...Left`` is the subject's left (Apple documents ``eyeBlinkLeft`` as the left eye, seen from the
face, which is why it shows on the right of the camera image), and ICT-FaceKit's ``_L`` is the subject's left too.
Checked on the shipped head: it looks along +z with y up (nose tip at z = 13 cm), so +x is the subject's left; the
``eyeBlink_L`` delta's largest displacement is at x = +3.5 cm (the neutral's iBUG landmark 45, the subject's left
outer eye corner, is at x = +4.46), and ``jawLeft`` moves the jaw towards +x. So ``EyeBlinkLeft`` drives
``eyeBlink_L`` with no mirroring.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from puppet.capture.weights import WeightCapture

ARKIT_NAMES: tuple[str, ...] = (
    "EyeBlinkLeft",
    "EyeLookDownLeft",
    "EyeLookInLeft",
    "EyeLookOutLeft",
    "EyeLookUpLeft",
    "EyeSquintLeft",
    "EyeWideLeft",
    "EyeBlinkRight",
    "EyeLookDownRight",
    "EyeLookInRight",
    "EyeLookOutRight",
    "EyeLookUpRight",
    "EyeSquintRight",
    "EyeWideRight",
    "JawForward",
    "JawRight",
    "JawLeft",
    "JawOpen",
    "MouthClose",
    "MouthFunnel",
    "MouthPucker",
    "MouthRight",
    "MouthLeft",
    "MouthSmileLeft",
    "MouthSmileRight",
    "MouthFrownLeft",
    "MouthFrownRight",
    "MouthDimpleLeft",
    "MouthDimpleRight",
    "MouthStretchLeft",
    "MouthStretchRight",
    "MouthRollLower",
    "MouthRollUpper",
    "MouthShrugLower",
    "MouthShrugUpper",
    "MouthPressLeft",
    "MouthPressRight",
    "MouthLowerDownLeft",
    "MouthLowerDownRight",
    "MouthUpperUpLeft",
    "MouthUpperUpRight",
    "BrowDownLeft",
    "BrowDownRight",
    "BrowInnerUp",
    "BrowOuterUpLeft",
    "BrowOuterUpRight",
    "CheekPuff",
    "CheekSquintLeft",
    "CheekSquintRight",
    "NoseSneerLeft",
    "NoseSneerRight",
    "TongueOut",
)
"""The 52 blendshapes as Live Link Face spells them, in the order of its CSV columns (the canonical spelling)."""

APPLE_NAMES: tuple[str, ...] = tuple(n[0].lower() + n[1:] for n in ARKIT_NAMES)
"""The same, as ``ARFaceAnchor.BlendShapeLocation`` names them in Swift: ``eyeBlinkLeft``, ``jawOpen``, ..."""

_DIRECTIONS = {"JawLeft", "JawRight", "MouthLeft", "MouthRight"}
"""Names ending in Left/Right that are a movement towards a side, not one side of a pair."""


def _side(name: str) -> str | None:
    """``"Left"``/``"Right"`` for a shape on one side of the face, None for a midline or unsplit one."""
    if name in _DIRECTIONS:
        return None
    for side in ("Left", "Right"):
        if name.endswith(side):
            return side
    return None


def _raw_value(name: str) -> str:
    stem = name[0].lower() + name[1:]
    side = _side(name)
    return stem if side is None else f"{stem[: -len(side)]}_{side[0]}"


APPLE_RAW_VALUES: tuple[str, ...] = tuple(_raw_value(n) for n in ARKIT_NAMES)
"""The same as ARKit's string raw values (and most rigs, ICT's included): ``eyeBlink_L``, ``jawLeft``, ..."""

_SEPARATORS = re.compile(r"[\s_\-]+")


def _key(name: str) -> str:
    """A spelling-free key: case folded, ``prefix.`` dropped, ``_L``/``_R`` read as Left/Right, no separators."""
    s = str(name).strip().rsplit(".", 1)[-1].lower()
    if s.endswith(("_l", "_r")):
        s = s[:-2] + ("left" if s[-1] == "l" else "right")
    return _SEPARATORS.sub("", s)


_BY_KEY: dict[str, str] = {_key(n): n for n in ARKIT_NAMES}


def canonical(name: str) -> str | None:
    """The Live Link Face spelling of an ARKit blendshape name in any accepted spelling, else None.

    Accepted: ``EyeBlinkLeft`` (Live Link Face), ``eyeBlinkLeft`` (Swift), ``eyeBlink_L`` (ARKit's raw values),
    any case, with ``_``/``-``/space separators and a ``prefix.`` (``blendShape.jawOpen``).
    """
    return _BY_KEY.get(_key(name))


def rig_targets(arkit_name: str, rig_names: Sequence[str]) -> list[str]:
    """The rig shapes one ARKit weight drives: the rig's shape of the same name in any spelling, else (for a
    shape ARKit does not split by side) the rig's left and right halves of it, else none.

    ``EyeBlinkLeft`` -> ``["eyeBlink_L"]``, ``JawLeft`` -> ``["jawLeft"]``, ``BrowInnerUp`` ->
    ``["browInnerUp_L", "browInnerUp_R"]``, ``TongueOut`` -> ``[]`` on the ICT head. A name that is no ARKit name
    drives a rig shape spelled the same (case aside), so rig weights pass through.
    """
    rig = [str(r) for r in rig_names]
    name = canonical(arkit_name)
    if name is None:
        low = str(arkit_name).strip().lower()
        return [r for r in rig if r.lower() == low][:1]
    key = _key(name)
    direct = [r for r in rig if _key(r) == key]
    if direct:
        return direct[:1]
    if _side(name) is not None or name in _DIRECTIONS:
        return []
    out = []
    for side in ("left", "right"):
        out += [r for r in rig if _key(r) == key + side][:1]
    return out


def rig_weights(capture: WeightCapture, rig_names: Sequence[str]) -> tuple[np.ndarray, list[str]]:
    """The capture's weights on the rig's shapes: an (N, len(rig_names)) array, and the capture's names that drive
    no rig shape (``TongueOut`` on the ICT head). A rig shape no capture weight drives stays 0 (neutral); NaN
    (missing) weights stay NaN. A split ARKit weight (``CheekPuff``) goes to both of the rig's halves.
    """
    rig = [str(r) for r in rig_names]
    index = {r: j for j, r in enumerate(rig)}
    out = np.zeros((capture.n_frames, len(rig)), dtype=np.float64)
    driver: dict[str, str] = {}
    unmapped: list[str] = []
    for i, name in enumerate(capture.names):
        targets = rig_targets(name, rig)
        if not targets:
            unmapped.append(name)
            continue
        for t in targets:
            if t in driver:
                raise ValueError(f"capture weights {driver[t]!r} and {name!r} both drive the rig shape {t!r}")
            driver[t] = name
            out[:, index[t]] = capture.weights[:, i]
    return out, unmapped


def arkit_from_rig(rig_weights: np.ndarray, rig_names: Sequence[str]) -> np.ndarray:
    """The 52 ARKit weights (in :data:`ARKIT_NAMES` order) from weights on the rig's shapes, for export.

    ``rig_weights`` is (N, R) (or one frame, (R,)). An ARKit shape the rig splits takes the mean of its two sides
    (a side that is NaN is left out of the mean); one the rig lacks (``TongueOut`` on the ICT head) is 0.
    """
    w = np.asarray(rig_weights, dtype=np.float64)
    one = w.ndim == 1
    if one:
        w = w[None, :]
    rig = [str(r) for r in rig_names]
    if w.ndim != 2 or w.shape[1] != len(rig):
        raise ValueError(f"rig weights of shape {np.shape(rig_weights)} for {len(rig)} rig names")
    index = {r: j for j, r in enumerate(rig)}
    out = np.zeros((w.shape[0], len(ARKIT_NAMES)), dtype=np.float64)
    for k, name in enumerate(ARKIT_NAMES):
        cols = [index[t] for t in rig_targets(name, rig)]
        if len(cols) == 1:
            out[:, k] = w[:, cols[0]]
        elif cols:
            part = w[:, cols]
            n = np.isfinite(part).sum(axis=1)
            total = np.where(np.isfinite(part), part, 0.0).sum(axis=1)
            out[:, k] = np.divide(total, n, out=np.full(w.shape[0], np.nan), where=n > 0)
    return out[0] if one else out


__all__ = [
    "APPLE_NAMES",
    "APPLE_RAW_VALUES",
    "ARKIT_NAMES",
    "arkit_from_rig",
    "canonical",
    "rig_targets",
    "rig_weights",
]
