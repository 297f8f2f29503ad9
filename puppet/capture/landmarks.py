"""Region layouts of the landmark sets face trackers give: MediaPipe FaceMesh's 468 and the 68 iBUG points.

A video tracker names its landmarks by number, so the plain-words reading of a PCA component
(:func:`puppet.face.fit.describe`) needs to be told which numbers are the lips, the jaw, the eyes and the brows.
This module says so for the two layouts the readers produce:

* **MediaPipe FaceMesh** (468 vertices of its canonical face mesh; a landmark CSV ``frame,time_s,x0,y0,z0,...``
  reads them as ``L0`` .. ``L467``, see :mod:`puppet.capture.formats.csv`). With ``refine_landmarks`` MediaPipe
  adds ten iris points, ``L468`` .. ``L477``; they are no part of the mesh and read as no region.
* **iBUG 68** (the points OpenFace and dlib track: 0-16 the jaw line, 17-26 the brows, 27-35 the nose, 36-47 the
  eyes, 48-67 the mouth), as OpenFace's reader names them (``OF0`` .. ``OF67``) and as a 68-point landmark CSV does
  (``L0`` .. ``L67``).

The index lists of the lips, eyes, eyelids, brows, nose and face oval are MediaPipe's own (the ``FACEMESH_*``
connection sets of ``mediapipe/python/solutions/face_mesh_connections.py``), and the neutral face is MediaPipe's
canonical face model (``mediapipe/modules/face_geometry/data/canonical_face_model.obj``, its vertices in mm, to
0.01 mm); both are from MediaPipe, Copyright The MediaPipe Authors, licensed under the Apache License 2.0
(http://www.apache.org/licenses/LICENSE-2.0). The lip bodies (vertices between the contours), the jaw and chin,
the cheeks, the forehead and the rigid set were chosen for this project on that canonical face. The iBUG points'
MediaPipe vertices (:data:`IBUG_TO_MEDIAPIPE`, the community table also kept by :mod:`puppet.face.rig`) place the
iBUG neutral on the same canonical face.

Coordinates. Each layout's ``neutral`` is in the layouts' frame (:mod:`puppet.capture.layout`: mm, x toward the
subject's left, y up, z toward the viewer). The readers do *not* turn a tracker's coordinates into that frame:
MediaPipe gives image pixels with y pointing down and z away from the camera, OpenFace camera coordinates in mm
(x right, y down, z away), and a capture keeps them. Instead, a landmark layout reads a model in the face's own
frame: :func:`face_rotation` fits the model's mean face onto the layout's neutral (a similarity, no reflection)
and turns each component's displacement by that rotation before it is read. The words are then right whichever
way the tracker's axes point and however the head was turned to the camera (a y-down capture is the 180 degree
turn about x). The 39-marker default layout keeps its contract instead: its captures are in its frame already.

Two more allowances for trackers. Head stabilisation (:func:`puppet.capture.clean.stabilise`) knows only the
default layout's rigid markers, so a landmark capture is stabilised on every landmark, which spreads part of a
jaw opening over the whole head: the reading takes the mean shift of the layout's ``rigid`` landmarks back off
(:func:`skull_relative`). And a tracker's depth is a guess from one camera: where a reading picks a motion's
main axis, depth counts half (``depth_weight``).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from puppet.capture.layout import FaceLayout

# ------------------------------------------------------------------------------------------ MediaPipe FaceMesh
# From MediaPipe's face_mesh_connections.py (Apache-2.0): each contour as an ordered run of vertices, corner to
# corner. "Left" and "right" are the subject's: MediaPipe's FACEMESH_LEFT_EYE is the eye at the larger image x.
LIPS_OUTER_UPPER: tuple[int, ...] = (61, 185, 40, 39, 37, 0, 267, 269, 270, 409, 291)
LIPS_OUTER_LOWER: tuple[int, ...] = (61, 146, 91, 181, 84, 17, 314, 405, 321, 375, 291)
LIPS_INNER_UPPER: tuple[int, ...] = (78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308)
LIPS_INNER_LOWER: tuple[int, ...] = (78, 95, 88, 178, 87, 14, 317, 402, 318, 324, 308)
RIGHT_EYE_UPPER: tuple[int, ...] = (33, 246, 161, 160, 159, 158, 157, 173, 133)
RIGHT_EYE_LOWER: tuple[int, ...] = (33, 7, 163, 144, 145, 153, 154, 155, 133)
LEFT_EYE_UPPER: tuple[int, ...] = (263, 466, 388, 387, 386, 385, 384, 398, 362)
LEFT_EYE_LOWER: tuple[int, ...] = (263, 249, 390, 373, 374, 380, 381, 382, 362)
RIGHT_BROW_UPPER: tuple[int, ...] = (70, 63, 105, 66, 107)
RIGHT_BROW_LOWER: tuple[int, ...] = (46, 53, 52, 65, 55)
LEFT_BROW_UPPER: tuple[int, ...] = (300, 293, 334, 296, 336)
LEFT_BROW_LOWER: tuple[int, ...] = (276, 283, 282, 295, 285)
NOSE: tuple[int, ...] = (
    168, 6, 197, 195, 5, 4, 1, 19, 94, 2, 98, 97, 326, 327, 294, 278, 344, 440, 275, 45, 220, 115, 48, 64,
)  # fmt: skip
FACE_OVAL: tuple[int, ...] = (
    10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 361, 288, 397, 365, 379, 378, 400, 377,
    152, 148, 176, 149, 150, 136, 172, 58, 132, 93, 234, 127, 162, 21, 54, 103, 67, 109,
)  # fmt: skip
"""The face oval, clockwise on the image from the top of the forehead (10); 152 is the bottom of the chin."""

# Chosen for this project on the canonical face (see the module docstring).
MOUTH_CORNERS: tuple[int, ...] = (61, 291, 78, 308, 76, 306, 62, 292)
"""The outer (61, 291) and inner (78, 308) lip corners and the two vertices between them on each side."""
UPPER_LIP_BODY: tuple[int, ...] = (
    184, 408, 183, 407, 74, 304, 42, 272, 73, 303, 41, 271, 72, 302, 38, 268, 11, 12,
)  # fmt: skip
"""Upper-lip vertices between its outer and inner contours."""
LOWER_LIP_BODY: tuple[int, ...] = (
    77, 307, 96, 325, 90, 320, 89, 319, 180, 404, 179, 403, 85, 315, 86, 316, 15, 16,
)  # fmt: skip
"""Lower-lip vertices between its outer and inner contours."""
JAW: tuple[int, ...] = (
    18, 32, 58, 83, 106, 135, 136, 138, 140, 148, 149, 150, 152, 169, 170, 171, 172, 175, 176, 182, 194, 199,
    200, 201, 202, 204, 208, 210, 211, 262, 288, 313, 335, 364, 365, 367, 369, 377, 378, 379, 394, 395, 396,
    397, 400, 406, 418, 421, 422, 424, 428, 430, 431,
)  # fmt: skip
"""What the mandible carries: every vertex more than 5.2 mm below the mouth corners' level (the lips aside),
and the face oval from one jaw angle (58) round the chin (152) to the other (288)."""
CHIN: tuple[int, ...] = (18, 83, 313, 200, 201, 421, 199, 208, 428, 175, 171, 396, 152, 148, 377)
"""The chin: the jaw vertices within 15 mm of the midline (18 under the lower lip down to 152)."""
CHEEKS: tuple[int, ...] = (
    36, 43, 50, 57, 92, 100, 101, 116, 117, 118, 119, 120, 123, 137, 142, 147, 177, 186, 187, 192, 203, 205,
    206, 207, 212, 213, 214, 215, 216, 227, 266, 273, 280, 287, 322, 329, 330, 345, 346, 347, 348, 349, 352,
    366, 371, 376, 401, 410, 411, 416, 423, 425, 426, 427, 432, 433, 434, 435, 436, 447,
)  # fmt: skip
"""The cheeks: vertices more than 20 mm from the midline between the lower eyelids and the jaw (no nose, eye,
lip or oval vertex)."""
FOREHEAD: tuple[int, ...] = (
    68, 69, 104, 108, 151, 298, 299, 333, 337, 10, 338, 297, 332, 284, 251, 21, 54, 103, 67, 109,
)  # fmt: skip
"""The forehead above the brows, the top of the face oval included."""
RIGID: tuple[int, ...] = (10, 151, 9, 8, 168, 6, 197, 195, 133, 362, 33, 263)
"""Vertices that move with the skull only: the midline of the forehead and the nose bridge, and the eye corners."""
IRIS_RIGHT: tuple[int, ...] = (468, 469, 470, 471, 472)
IRIS_LEFT: tuple[int, ...] = (473, 474, 475, 476, 477)
"""MediaPipe's iris points (``refine_landmarks``): the centre, then four on the rim."""

MEDIAPIPE_N = 468
"""Vertices of the FaceMesh (without the iris points)."""

# MediaPipe's canonical face model (Apache-2.0), vertex by vertex in mm (x y z, four vertices a line).
_CANONICAL_MM = """
    0.00 -34.06 59.80  0.00 -11.27 74.76  0.00 -20.89 60.58  -4.64 9.55 66.34
    0.00 -4.63 75.87  0.00 3.66 72.43  0.00 24.73 57.89  -42.53 25.78 32.80
    0.00 40.19 52.85  0.00 48.86 53.85  0.00 82.62 44.82  0.00 -37.07 58.65
    0.00 -39.18 55.69  0.00 -39.94 52.19  0.00 -45.42 54.05  0.00 -47.46 55.29
    0.00 -50.20 56.01  0.00 -53.65 55.35  0.00 -61.50 50.71  0.00 -15.01 71.12
    -4.16 -14.66 64.48  -70.88 54.35 1.00  -26.29 20.36 38.48  -31.98 19.86 37.97
    -37.75 20.39 36.46  -44.66 24.23 31.55  -21.64 21.90 38.52  -32.08 32.24 41.16
    -26.74 32.05 40.92  -37.45 31.65 39.72  -41.61 30.59 37.20  -50.62 19.34 27.76
    -22.67 -74.26 43.90  -44.46 26.64 31.73  -72.15 22.63 0.73  -58.00 23.50 22.04
    -28.45 -7.21 44.33  -7.11 -33.29 58.77  -6.06 -39.25 54.45  -14.32 -35.01 54.96
    -19.15 -38.03 50.29  -11.31 -39.74 51.90  -15.64 -40.83 48.42  -26.50 -50.04 41.88
    -4.27 -10.94 73.61  -4.96 -4.76 74.40  -52.53 38.82 33.63  -17.19 9.75 45.58
    -16.09 -9.43 58.14  -16.51 -6.11 55.81  -47.66 -7.02 35.35  -4.78 2.96 71.01
    -37.35 45.08 45.50  -45.89 43.02 40.48  -62.79 66.15 14.26  -12.21 41.42 51.06
    -21.93 31.00 40.01  -31.03 -43.53 40.96  -67.20 -47.89 -17.45  -11.94 -13.07 57.38
    -7.30 -15.94 58.33  -24.56 -43.43 42.84  -22.05 -43.05 41.62  -49.86 48.02 37.52
    -15.92 -12.58 54.57  -26.45 45.25 49.22  -27.60 51.01 50.16  -35.24 80.06 37.29
    -56.00 57.15 27.24  -30.64 65.66 45.30  -57.21 42.55 28.31  -63.74 47.86 15.92
    -6.73 -36.88 57.38  -12.63 -37.88 54.18  -17.33 -39.53 50.01  -10.44 -14.65 56.62
    -23.21 -43.29 42.58  -20.57 -44.78 45.21  -21.53 -42.76 40.38  -9.47 -10.35 65.12
    -14.69 -40.36 46.05  -10.24 -39.90 49.27  -5.33 -39.93 51.38  -7.70 -60.95 49.86
    -7.00 -52.92 54.48  -6.70 -49.50 55.10  -6.31 -46.95 54.49  -5.83 -45.18 53.40
    -15.37 -44.23 47.45  -16.16 -44.76 48.14  -17.29 -46.19 48.54  -18.39 -48.29 48.24
    -23.68 -31.06 48.68  -75.42 -10.49 -24.31  0.00 -17.24 66.01  -18.27 -44.00 43.99
    -19.30 -44.12 44.97  -5.97 -20.14 58.66  -14.06 -17.14 52.41  -6.62 -18.19 58.64
    -23.42 5.72 42.94  -33.27 1.05 41.14  -17.26 -9.19 52.73  -51.33 74.86 26.60
    -45.39 63.20 36.83  -39.87 51.09 44.66  -21.70 -54.40 44.56  -13.96 50.12 53.16
    -16.20 65.99 49.21  -18.91 82.36 42.75  -41.96 22.35 33.75  -57.33 14.12 24.32
    -18.60 23.56 38.43  -49.89 30.75 30.84  -13.03 14.16 48.31  -13.06 -6.73 64.16
    -64.65 9.37 16.90  -52.59 9.46 29.74  -44.32 7.22 35.23  -33.01 8.62 38.73
    -24.30 11.31 40.39  -18.21 14.68 42.24  -5.63 23.08 55.67  -63.38 -5.29 18.81
    -55.88 32.08 26.88  -2.43 -14.63 70.71  -16.11 3.39 48.95  -77.43 23.65 -20.05
    -13.91 18.51 44.49  -17.86 -9.78 48.50  -46.71 26.64 30.84  -13.34 -2.84 60.97
    -72.71 -28.91 -22.52  -18.56 25.85 37.58  -9.23 0.73 66.72  -50.01 -61.35 18.93
    -50.85 -71.79 7.15  -71.59 -8.12 -0.72  -58.43 -52.48 9.24  -68.47 36.63 7.25
    -24.13 -82.59 41.19  -1.80 -16.90 65.73  -21.04 -1.64 45.66  -64.08 22.36 15.61
    -36.70 23.60 36.35  -31.77 22.94 37.76  -21.96 -45.98 44.80  -62.35 -19.44 16.64
    -12.93 -92.96 40.94  -32.11 -85.33 28.02  -40.69 -79.93 19.25  0.00 65.45 50.27
    0.00 -94.03 42.64  -27.24 23.16 37.77  -22.88 23.99 36.98  -19.98 24.97 36.89
    -61.30 33.99 20.39  -22.88 28.87 37.75  -27.24 29.62 38.72  -31.77 29.64 38.77
    -36.70 29.28 37.24  -40.18 28.57 34.83  -75.56 41.07 -9.92  -40.18 24.84 34.41
    0.00 -25.22 59.32  -17.76 -26.84 52.13  -12.22 -11.82 59.52  -7.31 -25.37 58.15
    0.00 32.71 52.36  -41.35 -69.97 26.72  -33.12 -76.61 33.83  -13.14 -86.40 47.02
    -59.41 -62.24 -6.31  -19.98 27.44 37.44  -9.01 12.37 57.54  0.00 -87.65 48.91
    -23.09 -89.74 36.09  -69.54 -24.40 -1.31  -10.99 -44.59 51.21  -11.81 -45.80 51.90
    -12.56 -47.88 52.37  -13.25 -51.07 52.05  -15.46 -58.19 47.58  -19.54 -41.84 44.32
    -21.18 -41.37 45.55  -22.85 -40.51 45.82  -28.50 -36.66 44.85  -52.79 -22.39 28.61
    -9.47 19.08 51.97  -13.14 31.05 42.31  -17.80 28.60 38.82  -18.45 -40.99 42.47
    -54.36 -40.30 21.10  -7.66 31.82 48.61  -19.39 -66.14 45.21  0.00 10.59 67.75
    -5.17 15.84 61.48  0.00 17.28 63.17  -12.47 2.30 56.81  0.00 -79.42 51.81
    0.00 -69.91 51.53  -9.98 -69.31 49.80  -32.89 -53.83 37.96  -23.12 -15.66 45.90
    -26.80 -61.12 40.96  -38.33 -15.37 41.38  -29.62 -22.74 44.41  -43.87 -26.83 36.44
    -12.17 -78.34 49.69  -15.42 -1.37 52.01  -38.78 -60.42 33.11  -30.84 -68.10 38.14
    -37.47 -45.04 37.26  -60.94 -32.06 14.73  -45.89 -47.29 29.83  -65.83 -39.41 0.70
    -34.93 -31.96 41.30  -12.56 8.02 53.08  -11.26 -9.34 65.39  -14.43 -11.43 59.05
    -9.23 -5.29 70.03  -17.55 35.29 43.28  -26.33 37.14 43.65  -33.88 37.22 43.09
    -40.76 36.75 40.76  -46.23 34.75 36.46  -51.72 25.36 26.71  -72.97 7.63 -0.49
    -47.07 16.51 31.10  -40.72 14.77 34.77  -32.70 14.71 37.32  -25.28 16.17 38.65
    -19.71 18.59 39.62  -15.80 20.98 40.85  -76.64 6.73 -24.36  -13.97 -13.40 56.30
    -8.85 6.59 62.33  -7.67 -9.68 70.78  -4.60 -13.34 67.87  -7.49 -10.68 67.98
    -12.36 -15.86 54.80  -3.87 -14.10 69.58  -3.20 -16.08 65.09  -16.40 25.56 38.64
    -12.56 24.67 42.04  -10.31 23.83 46.16  -42.53 27.72 33.15  -45.30 29.10 33.40
    4.64 9.55 66.34  42.53 25.78 32.80  4.16 -14.66 64.48  70.88 54.35 1.00
    26.29 20.36 38.48  31.98 19.86 37.97  37.75 20.39 36.46  44.66 24.23 31.55
    21.64 21.90 38.52  32.08 32.24 41.16  26.74 32.05 40.92  37.45 31.65 39.72
    41.61 30.59 37.20  50.62 19.34 27.76  22.67 -74.26 43.90  44.46 26.64 31.73
    72.15 22.63 0.73  58.00 23.50 22.04  28.45 -7.21 44.33  7.11 -33.29 58.77
    6.06 -39.25 54.45  14.32 -35.01 54.96  19.15 -38.03 50.29  11.31 -39.74 51.90
    15.64 -40.83 48.42  26.50 -50.04 41.88  4.27 -10.94 73.61  4.96 -4.76 74.40
    52.53 38.82 33.63  17.19 9.75 45.58  16.09 -9.43 58.14  16.51 -6.11 55.81
    47.66 -7.02 35.35  4.78 2.96 71.01  37.35 45.08 45.50  45.89 43.02 40.48
    62.79 66.15 14.26  12.21 41.42 51.06  21.93 31.00 40.01  31.03 -43.53 40.96
    67.20 -47.89 -17.45  11.94 -13.07 57.38  7.30 -15.94 58.33  24.56 -43.43 42.84
    22.05 -43.05 41.62  49.86 48.02 37.52  15.92 -12.58 54.57  26.45 45.25 49.22
    27.60 51.01 50.16  35.24 80.06 37.29  56.00 57.15 27.24  30.64 65.66 45.30
    57.21 42.55 28.31  63.74 47.86 15.92  6.73 -36.88 57.38  12.63 -37.88 54.18
    17.33 -39.53 50.01  10.44 -14.65 56.62  23.21 -43.29 42.58  20.57 -44.78 45.21
    21.53 -42.76 40.38  9.47 -10.35 65.12  14.69 -40.36 46.05  10.24 -39.90 49.27
    5.33 -39.93 51.38  7.70 -60.95 49.86  7.00 -52.92 54.48  6.70 -49.50 55.10
    6.31 -46.95 54.49  5.83 -45.18 53.40  15.37 -44.23 47.45  16.16 -44.76 48.14
    17.29 -46.19 48.54  18.39 -48.29 48.24  23.68 -31.06 48.68  75.42 -10.49 -24.31
    18.27 -44.00 43.99  19.30 -44.12 44.97  5.97 -20.14 58.66  14.06 -17.14 52.41
    6.62 -18.19 58.64  23.42 5.72 42.94  33.27 1.05 41.14  17.26 -9.19 52.73
    51.33 74.86 26.60  45.39 63.20 36.83  39.87 51.09 44.66  21.70 -54.40 44.56
    13.96 50.12 53.16  16.20 65.99 49.21  18.91 82.36 42.75  41.96 22.35 33.75
    57.33 14.12 24.32  18.60 23.56 38.43  49.89 30.75 30.84  13.03 14.16 48.31
    13.06 -6.73 64.16  64.65 9.37 16.90  52.59 9.46 29.74  44.32 7.22 35.23
    33.01 8.62 38.73  24.30 11.31 40.39  18.21 14.68 42.24  5.63 23.08 55.67
    63.38 -5.29 18.81  55.88 32.08 26.88  2.43 -14.63 70.71  16.11 3.39 48.95
    77.43 23.65 -20.05  13.91 18.51 44.49  17.86 -9.78 48.50  46.71 26.64 30.84
    13.34 -2.84 60.97  72.71 -28.91 -22.52  18.56 25.85 37.58  9.23 0.73 66.72
    50.01 -61.35 18.93  50.85 -71.79 7.15  71.59 -8.12 -0.72  58.43 -52.48 9.24
    68.47 36.63 7.25  24.13 -82.59 41.19  1.80 -16.90 65.73  21.04 -1.64 45.66
    64.08 22.36 15.61  36.70 23.60 36.35  31.77 22.94 37.76  21.96 -45.98 44.80
    62.35 -19.44 16.64  12.93 -92.96 40.94  32.11 -85.33 28.02  40.69 -79.93 19.25
    27.24 23.16 37.77  22.88 23.99 36.98  19.98 24.97 36.89  61.30 33.99 20.39
    22.88 28.87 37.75  27.24 29.62 38.72  31.77 29.64 38.77  36.70 29.28 37.24
    40.18 28.57 34.83  75.56 41.07 -9.92  40.18 24.84 34.41  17.76 -26.84 52.13
    12.22 -11.82 59.52  7.31 -25.37 58.15  41.35 -69.97 26.72  33.12 -76.61 33.83
    13.14 -86.40 47.02  59.41 -62.24 -6.31  19.98 27.44 37.44  9.01 12.37 57.54
    23.09 -89.74 36.09  69.54 -24.40 -1.31  10.99 -44.59 51.21  11.81 -45.80 51.90
    12.56 -47.88 52.37  13.25 -51.07 52.05  15.46 -58.19 47.58  19.54 -41.84 44.32
    21.18 -41.37 45.55  22.85 -40.51 45.82  28.50 -36.66 44.85  52.79 -22.39 28.61
    9.47 19.08 51.97  13.14 31.05 42.31  17.80 28.60 38.82  18.45 -40.99 42.47
    54.36 -40.30 21.10  7.66 31.82 48.61  19.39 -66.14 45.21  5.17 15.84 61.48
    12.47 2.30 56.81  9.98 -69.31 49.80  32.89 -53.83 37.96  23.12 -15.66 45.90
    26.80 -61.12 40.96  38.33 -15.37 41.38  29.62 -22.74 44.41  43.87 -26.83 36.44
    12.17 -78.34 49.69  15.42 -1.37 52.01  38.78 -60.42 33.11  30.84 -68.10 38.14
    37.47 -45.04 37.26  60.94 -32.06 14.73  45.89 -47.29 29.83  65.83 -39.41 0.70
    34.93 -31.96 41.30  12.56 8.02 53.08  11.26 -9.34 65.39  14.43 -11.43 59.05
    9.23 -5.29 70.03  17.55 35.29 43.28  26.33 37.14 43.65  33.88 37.22 43.09
    40.76 36.75 40.76  46.23 34.75 36.46  51.72 25.36 26.71  72.97 7.63 -0.49
    47.07 16.51 31.10  40.72 14.77 34.77  32.70 14.71 37.32  25.28 16.17 38.65
    19.71 18.59 39.62  15.80 20.98 40.85  76.64 6.73 -24.36  13.97 -13.40 56.30
    8.85 6.59 62.33  7.67 -9.68 70.78  4.60 -13.34 67.87  7.49 -10.68 67.98
    12.36 -15.86 54.80  3.87 -14.10 69.58  3.20 -16.08 65.09  16.40 25.56 38.64
    12.56 24.67 42.04  10.31 23.83 46.16  42.53 27.72 33.15  45.30 29.10 33.40"""

# --------------------------------------------------------------------------------------------------- iBUG 68
IBUG_TO_MEDIAPIPE: tuple[int, ...] = (
    # jaw line 0-16, from the subject's right
    162, 234, 93, 58, 172, 136, 149, 148, 152, 377, 378, 365, 397, 288, 323, 454, 389,
    # brows: right 17-21, left 22-26
    71, 63, 105, 66, 107, 336, 296, 334, 293, 301,
    # nose bridge 27-30, nostrils 31-35
    168, 197, 5, 4, 75, 97, 2, 326, 305,
    # right eye 36-41, left eye 42-47
    33, 160, 158, 133, 153, 144, 362, 385, 387, 263, 373, 380,
    # outer lip 48-59, inner lip 60-67
    61, 39, 37, 0, 267, 269, 291, 405, 314, 17, 84, 181, 78, 82, 13, 312, 308, 317, 14, 87,
)  # fmt: skip
"""The FaceMesh vertex of each iBUG landmark 0..67 (the community iBUG-68 subset of the FaceMesh topology)."""

# The iBUG 68 regions. The jaw line (0-16) is split by what moves it: 4-12 lie on the mandible (the jaw, 8 the
# chin), 1-3 and 13-15 run up the cheeks, 0 and 16 sit beside the ears.
IBUG_REGIONS: dict[str, tuple[int, ...]] = {
    "jaw": tuple(range(4, 13)),
    "upper_lip": (49, 50, 51, 52, 53, 61, 62, 63),
    "lower_lip": (55, 56, 57, 58, 59, 65, 66, 67),
    "mouth_corners": (48, 54, 60, 64),
    "cheeks": (1, 2, 3, 13, 14, 15),
    "brows": tuple(range(17, 27)),
    "eyes": tuple(range(36, 48)),
    "nose": tuple(range(27, 36)),
    "face_outline": (0, 16),
}
IBUG_RIGID: tuple[int, ...] = (27, 28, 29, 30, 33, 36, 39, 42, 45)
"""The nose bridge and tip and the four eye corners."""
IBUG_CHIN: tuple[int, ...] = (7, 8, 9)
IBUG_UPPER_LIDS: tuple[int, ...] = (37, 38, 43, 44)
IBUG_LOWER_LIDS: tuple[int, ...] = (40, 41, 46, 47)
IBUG_EYE_CORNERS: tuple[int, ...] = (36, 39, 42, 45)

# ------------------------------------------------------------------------------------------------- the layouts
REGION_WORDS: dict[str, str] = {
    "jaw": "jaw",
    "chin": "chin",
    "upper_lip": "upper lip",
    "lower_lip": "lower lip",
    "mouth_corners": "mouth corner",
    "cheeks": "cheek",
    "brows": "brow",
    "eyes": "eye",
    "upper_eyelids": "upper eyelid",
    "lower_eyelids": "lower eyelid",
    "eye_corners": "eye corner",
    "nose": "nose",
    "forehead": "forehead",
    "face_oval": "side of the face",
    "face_outline": "side of the face",
}
"""A region (or a finer part of one) in words, as a top marker is named: "lower lip (L14)"."""


@dataclass(frozen=True, eq=False)
class LandmarkLayout(FaceLayout):
    """A tracker's landmark layout: a :class:`FaceLayout` (its neutral the canonical face, its regions keyed as
    the reading expects) with a title, words for each landmark and the extra names a capture may carry.

    ``labels`` names each landmark in words ("right upper eyelid"); ``optional`` are names a capture of this
    layout may have beyond ``names`` (MediaPipe's iris points), which belong to no region. ``depth_weight``
    scales the depth (z, in the layout's frame) where a reading picks a motion's main axis: a tracker guesses
    depth from one camera (MediaPipe's z is inferred, and on the GRID clips a jaw opening comes out farther back
    than down once the head is stabilised on the upper face alone), so it counts half.
    """

    title: str = ""
    labels: dict[str, str] = field(default_factory=dict)
    optional: tuple[str, ...] = ()
    depth_weight: float = 0.5

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "labels", {str(k): str(v) for k, v in dict(self.labels).items()})
        object.__setattr__(self, "optional", tuple(str(n) for n in self.optional))

    def label(self, name: str) -> str:
        """A landmark in words ("lower lip"), or the name itself when the layout has no words for it."""
        return self.labels.get(name, name)


def _canonical() -> np.ndarray:
    return np.array(_CANONICAL_MM.split(), dtype=np.float64).reshape(MEDIAPIPE_N, 3)


def _mirror_of(points: np.ndarray, axis: int = 0) -> np.ndarray:
    """Each point's mirror partner across the plane ``axis = 0`` (itself on the plane): the nearest point to
    its reflection, which on the exactly symmetric canonical face is an exact match."""
    flipped = points.copy()
    flipped[:, axis] *= -1.0
    d = np.linalg.norm(points[:, None, :] - flipped[None, :, :], axis=2)
    return np.argmin(d, axis=1)


def _pairs(neutral: np.ndarray) -> tuple[tuple[tuple[int, int], ...], tuple[int, ...]]:
    mirror = _mirror_of(neutral)
    if not np.array_equal(mirror[mirror], np.arange(len(neutral))):
        raise ValueError("the neutral face is not left/right symmetric")
    pairs = tuple((int(i), int(mirror[i])) for i in range(len(neutral)) if neutral[i, 0] > 0)
    midline = tuple(int(i) for i in range(len(neutral)) if mirror[i] == i)
    return pairs, midline


def _chain_links(runs: Sequence[Sequence[int]], closed: Sequence[Sequence[int]] = ()) -> list[tuple[int, int]]:
    links: list[tuple[int, int]] = []
    for run in runs:
        links += list(zip(run[:-1], run[1:], strict=True))
    for loop in closed:
        links += list(zip(loop, (*loop[1:], loop[0]), strict=True))
    return links


def _labels(
    neutral: np.ndarray, names: Sequence[str], parts: dict[str, Sequence[int]], order: Sequence[str]
) -> dict[str, str]:
    """Words for every landmark: its part (the first of ``order`` that holds it) with its side ("left" for the
    subject's left, x > 0), and for a landmark in no part "near the" part of its nearest labelled neighbour."""
    part_of: dict[int, str] = {}
    for key in order:
        for i in parts.get(key, ()):
            part_of.setdefault(int(i), key)

    def words(i: int, key: str) -> str:
        x = neutral[i, 0]
        side = "left " if x > 0.5 else "right " if x < -0.5 else ""
        return side + REGION_WORDS.get(key, key.replace("_", " "))

    out = {names[i]: words(i, key) for i, key in part_of.items()}
    known = np.array(sorted(part_of))
    for i in range(len(names)):
        if i in part_of:
            continue
        j = int(known[np.argmin(np.linalg.norm(neutral[known] - neutral[i], axis=1))])
        out[names[i]] = "near the " + words(j, part_of[j])
    return out


def _regions_by_name(regions: dict[str, Sequence[int]], names: Sequence[str]) -> dict[str, tuple[str, ...]]:
    return {k: tuple(names[i] for i in v) for k, v in regions.items()}


def _mediapipe_layout() -> LandmarkLayout:
    neutral = _canonical()
    names = tuple(f"L{i}" for i in range(MEDIAPIPE_N))
    pairs, midline = _pairs(neutral)
    corners = set(MOUTH_CORNERS)

    def inner(*runs: Sequence[int]) -> tuple[int, ...]:
        return tuple(dict.fromkeys(i for run in runs for i in run if i not in corners))

    eyes_upper = RIGHT_EYE_UPPER[1:-1] + LEFT_EYE_UPPER[1:-1]
    eyes_lower = RIGHT_EYE_LOWER[1:-1] + LEFT_EYE_LOWER[1:-1]
    eye_corners = (33, 133, 263, 362)
    regions = {
        "jaw": JAW,
        "upper_lip": inner(LIPS_OUTER_UPPER, LIPS_INNER_UPPER, UPPER_LIP_BODY),
        "lower_lip": inner(LIPS_OUTER_LOWER, LIPS_INNER_LOWER, LOWER_LIP_BODY),
        "mouth_corners": MOUTH_CORNERS,
        "cheeks": CHEEKS,
        "brows": RIGHT_BROW_UPPER + RIGHT_BROW_LOWER + LEFT_BROW_UPPER + LEFT_BROW_LOWER,
        "eyes": eye_corners + eyes_upper + eyes_lower,
        "nose": NOSE,
        "forehead": FOREHEAD,
        "face_oval": tuple(i for i in FACE_OVAL if i not in JAW and i not in FOREHEAD),
    }
    parts = {
        **regions,
        "chin": CHIN,
        "upper_eyelids": eyes_upper,
        "lower_eyelids": eyes_lower,
        "eye_corners": eye_corners,
    }
    order = ("chin", "jaw", "upper_lip", "lower_lip", "mouth_corners", "upper_eyelids", "lower_eyelids",
             "eye_corners", "brows", "nose", "cheeks", "forehead", "face_oval")  # fmt: skip
    links = _chain_links(
        (LIPS_OUTER_UPPER, LIPS_OUTER_LOWER, LIPS_INNER_UPPER, LIPS_INNER_LOWER, RIGHT_EYE_UPPER,
         RIGHT_EYE_LOWER, LEFT_EYE_UPPER, LEFT_EYE_LOWER, RIGHT_BROW_UPPER, RIGHT_BROW_LOWER, LEFT_BROW_UPPER,
         LEFT_BROW_LOWER, (168, 6, 197, 195, 5, 4, 1, 19, 94, 2), (98, 97, 2, 326, 327),
         (4, 45, 220, 115, 48, 64, 98), (4, 275, 440, 344, 278, 294, 327)),
        closed=(FACE_OVAL,),
    )  # fmt: skip
    return LandmarkLayout(
        names=names,
        neutral=neutral,
        pairs=pairs,
        midline=midline,
        rigid=tuple(names[i] for i in RIGID),
        links=tuple(links),
        triangles=np.zeros((0, 3), dtype=np.int64),
        regions=_regions_by_name(regions, names),
        symmetry_axis=0,
        title="MediaPipe",
        labels=_labels(neutral, names, parts, order),
        optional=tuple(f"L{i}" for i in IRIS_RIGHT + IRIS_LEFT),
    )


def _ibug_layout(prefix: str) -> LandmarkLayout:
    neutral = _canonical()[list(IBUG_TO_MEDIAPIPE)]
    names = tuple(f"{prefix}{i}" for i in range(68))
    pairs, midline = _pairs(neutral)
    parts = {
        **IBUG_REGIONS,
        "chin": IBUG_CHIN,
        "upper_eyelids": IBUG_UPPER_LIDS,
        "lower_eyelids": IBUG_LOWER_LIDS,
        "eye_corners": IBUG_EYE_CORNERS,
    }
    order = ("chin", "jaw", "upper_lip", "lower_lip", "mouth_corners", "upper_eyelids", "lower_eyelids",
             "eye_corners", "brows", "nose", "cheeks", "face_outline")  # fmt: skip
    links = _chain_links(
        (range(0, 17), range(17, 22), range(22, 27), range(27, 31), range(31, 36)),
        closed=(range(36, 42), range(42, 48), range(48, 60), range(60, 68)),
    )
    return LandmarkLayout(
        names=names,
        neutral=neutral,
        pairs=pairs,
        midline=midline,
        rigid=tuple(names[i] for i in IBUG_RIGID),
        links=tuple((int(a), int(b)) for a, b in links),
        triangles=np.zeros((0, 3), dtype=np.int64),
        regions=_regions_by_name(IBUG_REGIONS, names),
        symmetry_axis=0,
        title="iBUG 68",
        labels=_labels(neutral, names, parts, order),
    )


@functools.cache
def mediapipe_layout() -> LandmarkLayout:
    """MediaPipe FaceMesh's 468 landmarks as the landmark CSV names them (``L0`` .. ``L467``)."""
    return _mediapipe_layout()


@functools.cache
def ibug_layout(prefix: str = "OF") -> LandmarkLayout:
    """The 68 iBUG landmarks named ``{prefix}0`` .. ``{prefix}67``: ``OF`` as OpenFace's reader names them, ``L``
    as a 68-point landmark CSV does."""
    return _ibug_layout(prefix)


def known_layouts() -> tuple[LandmarkLayout, ...]:
    """The landmark layouts :func:`landmark_layout_for` recognises."""
    return (mediapipe_layout(), ibug_layout("OF"), ibug_layout("L"))


MIN_PRESENT = 0.9
"""The share of a layout's landmarks a capture must keep to be read with it (a few dropped ones are fine)."""


def landmark_layout_for(names: Sequence[str]) -> LandmarkLayout | None:
    """The landmark layout of a capture's marker names (any order), or None.

    A capture matches a layout when every name is one of the layout's (or of its ``optional`` names, MediaPipe's
    iris points) and it keeps at least :data:`MIN_PRESENT` of the layout's landmarks: a few dropped (never seen,
    so left out of the fit) still read. The regions then hold names the capture may lack; readers skip those.
    """
    have = set(names)
    if not have:
        return None
    for layout in known_layouts():
        own = set(layout.names)
        if have - own - set(layout.optional):
            continue
        if len(have & own) >= MIN_PRESENT * layout.n_markers:
            return layout
    return None


def face_rotation(layout: FaceLayout | None, names: Sequence[str], mean: np.ndarray) -> np.ndarray:
    """The rotation (3, 3) that turns a displacement in a model's coordinates into the layout's frame (x toward
    the subject's left, y up, z toward the viewer): ``R @ d``.

    For a :class:`LandmarkLayout` it is the rotation of the similarity fitting the model's mean face (M, 3, in
    the order of ``names``) onto the layout's neutral, over the landmarks both have: a MediaPipe or OpenFace
    capture (y down, z away from the camera) comes out y up and z forward, and a head turned to the camera comes
    out frontal. Any other layout (the default one) declares its captures to be in its frame: the identity.
    """
    if not isinstance(layout, LandmarkLayout):
        return np.eye(3)
    mean = np.asarray(mean, dtype=np.float64).reshape(-1, 3)
    where = {n: i for i, n in enumerate(layout.names)}
    both = [(i, where[n]) for i, n in enumerate(names) if n in where]
    if len(both) < 3:
        return np.eye(3)
    src = mean[[i for i, _ in both]]
    dst = layout.neutral[[j for _, j in both]]
    ok = np.isfinite(src).all(axis=1)
    if ok.sum() < 3:
        return np.eye(3)
    from puppet.capture.clean import umeyama

    try:
        _, rot, _ = umeyama(src[ok], dst[ok])
    except ValueError:
        return np.eye(3)
    return rot


def skull_relative(layout: FaceLayout | None, names: Sequence[str], disp: np.ndarray) -> np.ndarray:
    """A displacement (M, 3) less the mean displacement of its layout's rigid landmarks: the motion read
    against the skull.

    Head stabilisation on every landmark (what :func:`puppet.capture.clean.stabilise` does when a capture has
    none of the default layout's rigid markers) shifts the whole head by part of a jaw opening; taken back off,
    the jaw moves as it did. Only the shift is taken off: a rotation fitted to a dozen tracked points (most on
    the midline) is too unsure to remove. A layout that is not a :class:`LandmarkLayout`, or one whose rigid
    landmarks the capture lacks, leaves ``disp`` as it is.
    """
    disp = np.asarray(disp, dtype=np.float64)
    if not isinstance(layout, LandmarkLayout):
        return disp
    where = {n: i for i, n in enumerate(names)}
    idx = [where[n] for n in layout.rigid if n in where]
    return disp - disp[idx].mean(axis=0) if idx else disp
