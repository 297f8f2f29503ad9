"""The default 39-marker face layout: marker names, a neutral face, symmetry, wireframe, surface and regions.

The layout follows the marker set of Goudeaux, Chen et al. ("Principal Component Analysis for Facial Animation"):
39 markers, denser around the mouth. It is embedded so the synthetic generator, the renderer and the plain-words
description of PCA components all agree on the same face, and it round-trips through JSON so that a saved face
model can carry the layout it was built on.

Coordinate frame (millimetres, right-handed): ``x`` is lateral, positive towards the subject's left (the viewer's
right when looking at the face), with the symmetry plane at ``x = 0``; ``y`` points up; ``z`` points forward out of
the face towards the viewer. The origin is roughly the centre of the head, between the ears, at ear-canal height.
Markers named ``*_L`` have ``x > 0``; their ``*_R`` mirrors have ``x < 0``; unsuffixed markers lie on the midline.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

# One row per marker on the midline or on the subject's left; a left marker (x > 0) also yields its right mirror.
# (base name, x, y, z) in mm.
_SPEC: tuple[tuple[str, float, float, float], ...] = (
    ("FOREHEAD_C", 0.0, 78.0, 92.0),
    ("FOREHEAD", 36.0, 72.0, 84.0),
    ("TEMPLE", 60.0, 38.0, 58.0),
    ("BROW_IN", 14.0, 44.0, 96.0),
    ("BROW_MID", 30.0, 48.0, 92.0),
    ("BROW_OUT", 46.0, 42.0, 82.0),
    ("EYE_UPPER", 31.0, 30.0, 88.0),
    ("EYE_LOWER", 31.0, 18.0, 87.0),
    ("NOSE_BRIDGE", 0.0, 30.0, 98.0),
    ("NOSE_TIP", 0.0, -4.0, 118.0),
    ("NOSTRIL", 13.0, -12.0, 103.0),
    ("CHEEK", 46.0, 4.0, 84.0),
    ("CHEEK_LOW", 52.0, -26.0, 76.0),
    ("MOUTH_CORNER", 25.0, -38.0, 92.0),
    ("LIP_UPPER_C", 0.0, -30.5, 104.0),
    ("LIP_UPPER", 8.0, -31.0, 103.0),  # -> LIP_UPPER_L1 / LIP_UPPER_R1
    ("LIP_UPPER", 16.0, -33.0, 99.0),  # -> LIP_UPPER_L2 / LIP_UPPER_R2
    ("LIP_LOWER_C", 0.0, -46.0, 101.0),
    ("LIP_LOWER", 8.0, -45.5, 100.0),  # -> LIP_LOWER_L1 / LIP_LOWER_R1
    ("LIP_LOWER", 16.0, -43.0, 97.0),  # -> LIP_LOWER_L2 / LIP_LOWER_R2
    ("CHIN_UPPER", 0.0, -56.0, 96.0),
    ("CHIN", 0.0, -70.0, 99.0),
    ("JAW", 46.0, -58.0, 70.0),
)

# Wireframe edges on the midline and the left half (written with left names); each is mirrored to the right.
_LINKS_LEFT: tuple[tuple[str, str], ...] = (
    # forehead and brows
    ("FOREHEAD_C", "FOREHEAD_L"),
    ("BROW_IN_L", "BROW_MID_L"),
    ("BROW_MID_L", "BROW_OUT_L"),
    ("BROW_OUT_L", "TEMPLE_L"),
    ("BROW_IN_L", "NOSE_BRIDGE"),
    # eyes
    ("EYE_UPPER_L", "EYE_LOWER_L"),
    # nose
    ("NOSE_BRIDGE", "NOSE_TIP"),
    ("NOSE_TIP", "NOSTRIL_L"),
    ("NOSTRIL_L", "NOSTRIL_R"),
    # cheeks
    ("TEMPLE_L", "CHEEK_L"),
    ("CHEEK_L", "CHEEK_LOW_L"),
    ("CHEEK_L", "MOUTH_CORNER_L"),
    ("CHEEK_LOW_L", "JAW_L"),
    # upper lip contour
    ("MOUTH_CORNER_L", "LIP_UPPER_L2"),
    ("LIP_UPPER_L2", "LIP_UPPER_L1"),
    ("LIP_UPPER_L1", "LIP_UPPER_C"),
    # lower lip contour
    ("MOUTH_CORNER_L", "LIP_LOWER_L2"),
    ("LIP_LOWER_L2", "LIP_LOWER_L1"),
    ("LIP_LOWER_L1", "LIP_LOWER_C"),
    # chin and jaw line
    ("LIP_LOWER_C", "CHIN_UPPER"),
    ("CHIN_UPPER", "CHIN"),
    ("JAW_L", "CHIN"),
)

# Surface triangles on the midline and left half, counter-clockwise seen from +z (normals face the viewer); each
# is mirrored (with its winding reversed) to the right. The mouth, inside the lip contours, is left as a hole.
_TRIANGLES_LEFT: tuple[tuple[str, str, str], ...] = (
    ("BROW_IN_L", "FOREHEAD_L", "FOREHEAD_C"),
    ("NOSE_BRIDGE", "BROW_IN_L", "FOREHEAD_C"),
    ("BROW_MID_L", "FOREHEAD_L", "BROW_IN_L"),
    ("BROW_MID_L", "BROW_OUT_L", "FOREHEAD_L"),
    ("FOREHEAD_L", "BROW_OUT_L", "TEMPLE_L"),
    ("NOSE_BRIDGE", "EYE_UPPER_L", "BROW_IN_L"),
    ("EYE_UPPER_L", "BROW_MID_L", "BROW_IN_L"),
    ("BROW_MID_L", "EYE_UPPER_L", "BROW_OUT_L"),
    ("EYE_UPPER_L", "EYE_LOWER_L", "BROW_OUT_L"),
    ("EYE_LOWER_L", "EYE_UPPER_L", "NOSE_BRIDGE"),
    ("BROW_OUT_L", "EYE_LOWER_L", "TEMPLE_L"),
    ("EYE_LOWER_L", "CHEEK_L", "TEMPLE_L"),
    ("CHEEK_L", "CHEEK_LOW_L", "TEMPLE_L"),
    ("EYE_LOWER_L", "NOSE_BRIDGE", "NOSE_TIP"),
    ("NOSTRIL_L", "EYE_LOWER_L", "NOSE_TIP"),
    ("EYE_LOWER_L", "NOSTRIL_L", "CHEEK_L"),
    ("CHEEK_L", "NOSTRIL_L", "MOUTH_CORNER_L"),
    ("CHEEK_L", "MOUTH_CORNER_L", "CHEEK_LOW_L"),
    ("MOUTH_CORNER_L", "NOSTRIL_L", "LIP_UPPER_L2"),
    ("NOSTRIL_L", "LIP_UPPER_L1", "LIP_UPPER_L2"),
    ("LIP_UPPER_L1", "NOSTRIL_L", "LIP_UPPER_C"),
    ("LIP_UPPER_C", "NOSTRIL_L", "NOSE_TIP"),
    ("MOUTH_CORNER_L", "JAW_L", "CHEEK_LOW_L"),
    ("MOUTH_CORNER_L", "LIP_LOWER_L2", "JAW_L"),
    ("JAW_L", "LIP_LOWER_L2", "CHIN"),
    ("LIP_LOWER_L2", "CHIN_UPPER", "CHIN"),
    ("CHIN_UPPER", "LIP_LOWER_L2", "LIP_LOWER_L1"),
    ("LIP_LOWER_C", "CHIN_UPPER", "LIP_LOWER_L1"),
)

_REGIONS_LEFT: dict[str, tuple[str, ...]] = {
    "jaw": ("JAW_L", "CHIN", "CHIN_UPPER"),
    "lower_lip": ("LIP_LOWER_C", "LIP_LOWER_L1", "LIP_LOWER_L2"),
    "upper_lip": ("LIP_UPPER_C", "LIP_UPPER_L1", "LIP_UPPER_L2"),
    "mouth_corners": ("MOUTH_CORNER_L",),
    "cheeks": ("CHEEK_L", "CHEEK_LOW_L"),
    "brows": ("BROW_IN_L", "BROW_MID_L", "BROW_OUT_L"),
    "eyes": ("EYE_UPPER_L", "EYE_LOWER_L"),
    "nose": ("NOSE_BRIDGE", "NOSE_TIP", "NOSTRIL_L"),
    "forehead": ("FOREHEAD_C", "FOREHEAD_L", "TEMPLE_L"),
}

# Markers that move with the skull only (no facial muscle or jaw moves them): used to stabilise the head.
_RIGID_LEFT: tuple[str, ...] = ("FOREHEAD_C", "FOREHEAD_L", "TEMPLE_L", "NOSE_BRIDGE", "NOSE_TIP")


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class FaceLayout:
    """A marker layout: names, a neutral face (M, 3) in mm, left/right pairs, wireframe, surface and regions.

    ``pairs`` holds (left, right) index pairs and ``midline`` the unpaired indices; together they cover every
    marker once. ``symmetry_axis`` is the coordinate that a mirror negates (0: the x axis, plane x = 0).
    ``triangles`` is a (T, 3) int array wound counter-clockwise when seen from +z.
    """

    names: tuple[str, ...]
    neutral: np.ndarray
    pairs: tuple[tuple[int, int], ...]
    midline: tuple[int, ...]
    rigid: tuple[str, ...]
    links: tuple[tuple[int, int], ...]
    triangles: np.ndarray
    regions: dict[str, tuple[str, ...]] = field(default_factory=dict)
    symmetry_axis: int = 0

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        if len(set(names)) != len(names):
            raise ValueError("duplicate marker names in layout")
        m = len(names)
        neutral = np.asarray(self.neutral, dtype=np.float64)
        if neutral.shape != (m, 3):
            raise ValueError(f"neutral must be ({m}, 3), got {neutral.shape}")
        pairs = tuple((int(a), int(b)) for a, b in self.pairs)
        midline = tuple(int(i) for i in self.midline)
        covered = [i for p in pairs for i in p] + list(midline)
        if sorted(covered) != list(range(m)):
            raise ValueError("pairs and midline must cover every marker exactly once")
        links = tuple((int(a), int(b)) for a, b in self.links)
        triangles = np.asarray(self.triangles, dtype=np.int64).reshape(-1, 3)
        for idx in (np.asarray(links, dtype=np.int64).ravel(), triangles.ravel()):
            if idx.size and (idx.min() < 0 or idx.max() >= m):
                raise ValueError("link or triangle index out of range")
        known = set(names)
        rigid = tuple(str(n) for n in self.rigid)
        regions = {str(k): tuple(str(n) for n in v) for k, v in dict(self.regions).items()}
        unknown = (set(rigid) | {n for v in regions.values() for n in v}) - known
        if unknown:
            raise ValueError(f"unknown marker names: {', '.join(sorted(unknown))}")
        if self.symmetry_axis not in (0, 1, 2):
            raise ValueError(f"symmetry_axis must be 0, 1 or 2, got {self.symmetry_axis}")
        for name, value in (
            ("names", names),
            ("neutral", _ro(neutral)),
            ("pairs", pairs),
            ("midline", midline),
            ("rigid", rigid),
            ("links", links),
            ("triangles", _ro(triangles)),
            ("regions", regions),
            ("symmetry_axis", int(self.symmetry_axis)),
        ):
            object.__setattr__(self, name, value)

    @property
    def n_markers(self) -> int:
        """Number of markers in the layout."""
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of a marker by name (``KeyError`` listing the names when it is absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no marker {name!r}; markers are {', '.join(self.names)}") from None

    def indices(self, names: tuple[str, ...] | list[str]) -> np.ndarray:
        """Indices of several markers by name, in the order given."""
        return np.array([self.index(n) for n in names], dtype=np.int64)

    def mirror_index(self) -> np.ndarray:
        """For each marker the index of its left/right mirror (itself on the midline), an involution."""
        out = np.arange(self.n_markers)
        for a, b in self.pairs:
            out[a], out[b] = b, a
        return out

    def mirror(self, points: np.ndarray) -> np.ndarray:
        """Mirror marker positions (..., M, 3) across the symmetry plane, swapping left and right markers."""
        pts = np.asarray(points, dtype=np.float64)[..., self.mirror_index(), :].copy()
        pts[..., self.symmetry_axis] *= -1.0
        return pts

    def region_of(self, name: str) -> str:
        """The region a marker belongs to (``KeyError`` when the name is unknown or in no region)."""
        for region, members in self.regions.items():
            if name in members:
                return region
        self.index(name)  # raises for an unknown marker
        raise KeyError(f"marker {name!r} is in no region")

    def rigid_indices(self) -> np.ndarray:
        """Indices of the rigid (skull-only) markers."""
        return self.indices(self.rigid)


def _mirror_name(name: str) -> str:
    for left, right in (("_L", "_R"), ("_R", "_L")):
        if name.endswith(left):
            return name[: -len(left)] + right
        head, sep, tail = name.rpartition(left)
        if sep and tail.isdigit():
            return head + right + tail
    return name


def _is_left(name: str) -> bool:
    head, sep, tail = name.rpartition("_L")
    return bool(sep) and (tail == "" or tail.isdigit())


def _build_default() -> FaceLayout:
    names: list[str] = []
    points: list[tuple[float, float, float]] = []
    counts: dict[str, int] = {}
    for base, x, y, z in _SPEC:
        if x == 0.0:
            names.append(base)
            points.append((x, y, z))
            continue
        numbered = base.startswith("LIP_")
        if numbered:
            counts[base] = counts.get(base, 0) + 1
        suffix = str(counts[base]) if numbered else ""
        names += [f"{base}_L{suffix}", f"{base}_R{suffix}"]
        points += [(x, y, z), (-x, y, z)]
    index = {n: i for i, n in enumerate(names)}
    pairs = tuple((index[n], index[_mirror_name(n)]) for n in names if _is_left(n))
    midline = tuple(index[n] for n in names if _mirror_name(n) == n)

    def both(items: tuple[str, ...]) -> list[str]:
        """The given markers and their mirrors, in layout order."""
        return sorted({*items, *(_mirror_name(n) for n in items)}, key=index.__getitem__)

    links: list[tuple[int, int]] = []
    for a, b in _LINKS_LEFT:
        for e in ((a, b), (_mirror_name(a), _mirror_name(b))):
            key = (index[e[0]], index[e[1]])
            if key not in links and key[::-1] not in links:
                links.append(key)
    tris: list[tuple[int, int, int]] = []
    for a, b, c in _TRIANGLES_LEFT:
        tris.append((index[a], index[b], index[c]))
        tris.append((index[_mirror_name(a)], index[_mirror_name(c)], index[_mirror_name(b)]))
    regions = {k: tuple(both(v)) for k, v in _REGIONS_LEFT.items()}
    return FaceLayout(
        names=tuple(names),
        neutral=np.array(points),
        pairs=pairs,
        midline=midline,
        rigid=tuple(both(_RIGID_LEFT)),
        links=tuple(links),
        triangles=np.array(tris),
        regions=regions,
        symmetry_axis=0,
    )


DEFAULT_LAYOUT: FaceLayout = _build_default()
"""The embedded 39-marker layout (see the module docstring for its coordinate frame)."""


def layout_to_json(layout: FaceLayout = DEFAULT_LAYOUT) -> dict[str, Any]:
    """A JSON-ready dict of a layout (plain lists, numbers and strings) to store in a face model's metadata."""
    return {
        "names": list(layout.names),
        "neutral": [[float(v) for v in row] for row in layout.neutral],
        "pairs": [list(p) for p in layout.pairs],
        "midline": list(layout.midline),
        "symmetry_axis": int(layout.symmetry_axis),
        "rigid": list(layout.rigid),
        "links": [list(e) for e in layout.links],
        "triangles": [[int(v) for v in t] for t in layout.triangles],
        "regions": {k: list(v) for k, v in layout.regions.items()},
        "units": "mm",
    }


def layout_from_json(data: dict[str, Any]) -> FaceLayout:
    """Rebuild a :class:`FaceLayout` from :func:`layout_to_json` output (``midline`` defaults to the unpaired)."""
    names = tuple(data["names"])
    pairs = tuple((int(a), int(b)) for a, b in data.get("pairs", ()))
    if "midline" in data:
        midline = tuple(int(i) for i in data["midline"])
    else:
        paired = {i for p in pairs for i in p}
        midline = tuple(i for i in range(len(names)) if i not in paired)
    triangles = np.asarray(data.get("triangles", []), dtype=np.int64).reshape(-1, 3)
    return FaceLayout(
        names=names,
        neutral=np.asarray(data["neutral"], dtype=np.float64),
        pairs=pairs,
        midline=midline,
        rigid=tuple(data.get("rigid", ())),
        links=tuple((int(a), int(b)) for a, b in data.get("links", ())),
        triangles=triangles,
        regions={k: tuple(v) for k, v in data.get("regions", {}).items()},
        symmetry_axis=int(data.get("symmetry_axis", 0)),
    )
