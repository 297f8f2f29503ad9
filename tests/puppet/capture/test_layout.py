"""Consistency of the embedded default face layout: names, symmetry, wireframe, surface, regions, JSON."""

from __future__ import annotations

import json
import re
from collections import Counter

import numpy as np
import pytest

from puppet.capture.layout import DEFAULT_LAYOUT, FaceLayout, layout_from_json, layout_to_json

L = DEFAULT_LAYOUT


def test_names_unique_and_count():
    assert len(L.names) == 39 == L.n_markers
    assert len(set(L.names)) == 39
    assert L.neutral.shape == (39, 3)
    assert np.isfinite(L.neutral).all()
    for n in L.names:
        assert n == n.upper() and " " not in n


def test_lips_are_dense():
    lips = [n for n in L.names if n.startswith("LIP_") or n.startswith("MOUTH_CORNER")]
    assert 12 <= len(lips) <= 16


def test_pairs_and_midline_partition_and_mirror_exactly():
    covered = sorted([i for p in L.pairs for i in p] + list(L.midline))
    assert covered == list(range(39))
    assert L.symmetry_axis == 0
    for a, b in L.pairs:
        assert re.fullmatch(r".+_L\d?", L.names[a])
        assert L.names[b] == re.sub(r"_L(\d?)$", r"_R\1", L.names[a])
        assert L.neutral[a, 0] > 0
        np.testing.assert_array_equal(L.neutral[a] * [-1, 1, 1], L.neutral[b])
    for i in L.midline:
        assert L.neutral[i, 0] == 0.0
        assert not L.names[i].endswith(("_L", "_R"))


def test_mirror_index_is_an_involution():
    m = L.mirror_index()
    np.testing.assert_array_equal(m[m], np.arange(39))
    for i in L.midline:
        assert m[i] == i
    for a, b in L.pairs:
        assert m[a] == b and m[b] == a
    np.testing.assert_array_equal(L.mirror(L.neutral), L.neutral)


def test_index_and_region_of():
    for i, n in enumerate(L.names):
        assert L.index(n) == i
    with pytest.raises(KeyError):
        L.index("NOPE")
    assert L.region_of("CHIN") == "jaw"
    assert L.region_of("LIP_LOWER_C") == "lower_lip"
    assert L.region_of("BROW_MID_R") == "brows"
    with pytest.raises(KeyError):
        L.region_of("NOPE")


def test_regions_cover_every_marker_once():
    expected = {
        "jaw",
        "lower_lip",
        "upper_lip",
        "mouth_corners",
        "cheeks",
        "brows",
        "eyes",
        "nose",
        "forehead",
    }
    assert set(L.regions) == expected
    counts = Counter(n for members in L.regions.values() for n in members)
    assert set(counts) == set(L.names)
    assert all(c == 1 for c in counts.values())
    m = L.mirror_index()
    for members in L.regions.values():
        idx = L.indices(members)
        assert set(m[idx]) == set(idx)


def test_rigid_markers():
    assert {"FOREHEAD_C", "NOSE_BRIDGE", "TEMPLE_L", "TEMPLE_R"} <= set(L.rigid)
    assert len(L.rigid_indices()) >= 4
    idx = L.rigid_indices()
    assert set(L.mirror_index()[idx]) == set(idx)
    # not all collinear: good for a rigid fit
    pts = L.neutral[idx] - L.neutral[idx].mean(axis=0)
    assert np.linalg.matrix_rank(pts, tol=1.0) == 3


def test_links_valid_and_connected():
    links = np.array(L.links)
    assert links.min() >= 0 and links.max() < 39
    assert all(a != b for a, b in L.links)
    keys = {tuple(sorted(e)) for e in L.links}
    assert len(keys) == len(L.links)
    # every marker drawn, and mirrored links are links
    assert set(links.ravel()) == set(range(39))
    m = L.mirror_index()
    for a, b in L.links:
        assert tuple(sorted((m[a], m[b]))) in keys


def _edges(tris: np.ndarray) -> Counter:
    return Counter(tuple(sorted((int(t[i]), int(t[(i + 1) % 3])))) for t in tris for i in range(3))


def test_triangles_valid_nondegenerate_and_facing_viewer():
    t = L.triangles
    assert t.ndim == 2 and t.shape[1] == 3 and len(t) > 40
    assert t.min() >= 0 and t.max() < 39
    assert all(len(set(row)) == 3 for row in t.tolist())
    assert len({tuple(sorted(row)) for row in t.tolist()}) == len(t)
    p = L.neutral[t]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area = 0.5 * np.linalg.norm(n, axis=1)
    assert area.min() > 5.0  # mm^2
    unit = n / np.linalg.norm(n, axis=1, keepdims=True)
    assert (unit[:, 2] > 0).all()
    assert unit[:, 2].mean() > 0.5
    # no slivers in the frontal projection
    for tri in p[:, :, :2]:
        for i in range(3):
            u, v = tri[(i + 1) % 3] - tri[i], tri[(i + 2) % 3] - tri[i]
            ang = np.degrees(np.arccos(u @ v / np.linalg.norm(u) / np.linalg.norm(v)))
            assert ang > 10.0
    # every marker is on the surface
    assert set(t.ravel()) == set(range(39))


def test_triangulation_is_a_consistently_oriented_manifold():
    t = L.triangles
    edges = _edges(t)
    assert max(edges.values()) <= 2
    directed = Counter((int(r[i]), int(r[(i + 1) % 3])) for r in t for i in range(3))
    assert max(directed.values()) == 1  # shared edges run opposite ways: consistent winding
    # each vertex's fan is a single disc or half-disc (no bow ties)
    for v in range(39):
        around = [r for r in t.tolist() if v in r]
        opp = [tuple(sorted(set(r) - {v})) for r in around]
        adj: dict[int, set[int]] = {}
        for a, b in opp:
            adj.setdefault(a, set()).add(b)
            adj.setdefault(b, set()).add(a)
        seen, stack = set(), [next(iter(adj))]
        while stack:
            x = stack.pop()
            if x not in seen:
                seen.add(x)
                stack.extend(adj[x] - seen)
        assert seen == set(adj), L.names[v]
    # Euler characteristic of a disc with holes: V - E + F = 2 - 1 - holes (the mouth is one hole)
    chi = 39 - len(edges) + len(t)
    assert chi == 0


def test_mouth_is_a_hole():
    boundary = {e for e, c in _edges(L.triangles).items() if c == 1}
    ring = [
        "MOUTH_CORNER_L",
        "LIP_UPPER_L2",
        "LIP_UPPER_L1",
        "LIP_UPPER_C",
        "LIP_UPPER_R1",
        "LIP_UPPER_R2",
        "MOUTH_CORNER_R",
        "LIP_LOWER_R2",
        "LIP_LOWER_R1",
        "LIP_LOWER_C",
        "LIP_LOWER_L1",
        "LIP_LOWER_L2",
    ]
    idx = [L.index(n) for n in ring]
    for a, b in zip(idx, idx[1:] + idx[:1], strict=True):
        assert tuple(sorted((a, b))) in boundary


def test_triangulation_symmetric_under_mirroring():
    m = L.mirror_index()
    tris = {tuple(sorted(r)) for r in L.triangles.tolist()}
    mirrored = {tuple(sorted(m[r].tolist())) for r in L.triangles}
    assert tris == mirrored
    # mirroring a triangle's vertices flips its winding; reversing it restores +z normals
    p = L.neutral[m[L.triangles][:, [0, 2, 1]]]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    assert (n[:, 2] > 0).all()


def test_json_round_trip():
    d = layout_to_json(L)
    text = json.dumps(d)
    back = layout_from_json(json.loads(text))
    assert isinstance(back, FaceLayout)
    assert back.names == L.names
    np.testing.assert_array_equal(back.neutral, L.neutral)
    assert back.pairs == L.pairs and back.midline == L.midline
    assert back.rigid == L.rigid and back.links == L.links
    np.testing.assert_array_equal(back.triangles, L.triangles)
    assert back.regions == L.regions
    assert layout_to_json(back) == d
    for key in ("names", "pairs", "rigid", "links", "triangles", "regions", "neutral"):
        assert key in d
    d.pop("midline")
    assert layout_from_json(d).midline == L.midline


def test_layout_is_frozen_and_validates():
    with pytest.raises(AttributeError):
        L.names = ()  # type: ignore[misc]
    with pytest.raises(ValueError):
        L.neutral[0, 0] = 1.0
    d = layout_to_json(L)
    d["pairs"] = d["pairs"][1:]
    d.pop("midline")
    back = layout_from_json(d)  # the dropped pair becomes two midline markers: still a partition
    assert len(back.midline) == len(L.midline) + 2
    d = layout_to_json(L)
    d["triangles"][0][0] = 99
    with pytest.raises(ValueError):
        layout_from_json(d)
    d = layout_to_json(L)
    d["midline"] = d["midline"][1:]
    with pytest.raises(ValueError):
        layout_from_json(d)
