"""Where the real data beside the checkout lives (``shared/data``), and what the tests know about its meshes.

Tests that read it skip when it is absent. The ICT landmark finder is geometry fitted to that one head.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from puppet.face.meshbind import largest_component

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
MESH_DIR = SHARED_DATA / "mesh"
MEDIAPIPE = MESH_DIR / "mediapipe_canonical_face_model.obj"
ICT = MESH_DIR / "ict_generic_neutral_mesh.obj"

# MediaPipe canonical face (cm, x to the subject's left, y up, z forward, like the layout): vertex ids of the
# FaceMesh topology for the layout's landmarks (4 nose tip, 168 nasion, 0/17 outer upper/lower lip centre,
# 61/291 mouth corners, 152 chin, 159/145 and 386/374 the middle of the upper/lower lids).
MEDIAPIPE_LANDMARKS = {
    "NOSE_TIP": 4,
    "NOSE_BRIDGE": 168,
    "LIP_UPPER_C": 0,
    "LIP_LOWER_C": 17,
    "MOUTH_CORNER_L": 291,
    "MOUTH_CORNER_R": 61,
    "CHIN": 152,
    "EYE_UPPER_L": 386,
    "EYE_LOWER_L": 374,
    "EYE_UPPER_R": 159,
    "EYE_LOWER_R": 145,
}


def ict_landmarks(vertices: np.ndarray, faces: np.ndarray) -> dict[str, int]:
    """Midline landmarks of the ICT head (cm, y up, z forward, symmetric about x = 0), found by geometry on the
    outer midline profile of its skin (largest piece; the mouth bag and eyes are other pieces or inside): nose tip
    the most forward skin vertex, nasion the least forward profile point 1.5-5 cm above it, upper and lower lip the
    most forward points 2-3.5 and 3.6-5 cm below it, chin the most forward 5.5-7.5 cm below. Coplanar points fix
    a proper rotation, so five midline pairs align it."""
    skin = largest_component(len(vertices), faces)
    v = vertices
    nose = int(skin[np.argmax(v[skin, 2])])
    ny = v[nose, 1]
    mid = skin[(np.abs(v[skin, 0]) < 1e-4) & (v[skin, 2] > v[nose, 2] - 4)]
    bins = np.floor((v[mid, 1] - ny) / 0.15).astype(int)
    outer = np.array([mid[bins == b][np.argmax(v[mid[bins == b], 2])] for b in np.unique(bins)])

    def pick(lo: float, hi: float, most: bool) -> int:
        sel = outer[(v[outer, 1] - ny > lo) & (v[outer, 1] - ny < hi)]
        return int(sel[np.argmax(v[sel, 2])] if most else sel[np.argmin(v[sel, 2])])

    return {
        "NOSE_TIP": nose,
        "NOSE_BRIDGE": pick(1.5, 5.0, most=False),
        "LIP_UPPER_C": pick(-3.5, -2.0, most=True),
        "LIP_LOWER_C": pick(-5.0, -3.6, most=True),
        "CHIN": pick(-7.5, -5.5, most=True),
    }
