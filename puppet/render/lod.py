"""Levels of detail of a rig face: fewer triangles over a subset of the rig's own vertices.

A software rasteriser pays for every triangle it sets up, and the shipped head has 52,000 of them, most smaller
than a pixel or two in the studio window. :func:`decimate` simplifies each part of the rig on its own with quadric
edge collapses (the ``fast_simplification`` library's error metric and order), its borders kept where they are
(the lips, the eyelids and the seams between parts do not move), and replays every collapse as a half-edge
collapse: the vertex that goes is merged into the one that stays, at that vertex's own position. So a level of
detail is nothing but another triangle list over the same vertices: the expression shapes, the blend, the
materials and the markers all stay those of the full rig, and shading keeps the full mesh's normals.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np

__all__ = ["LOD_KEEP", "decimate", "surface_error", "write_lod"]

LOD_KEEP: dict[str, float] = {
    "face": 0.25,
    "head_and_neck": 0.25,
    "mouth_socket": 0.06,
    "gums_and_tongue": 0.08,
    "teeth": 0.08,
    "eyeball": 0.15,
    "eye_socket": 0.25,
}
"""The share of each part's triangles the studio window's level of detail keeps (a part named ``<name>_left``
or ``_right`` reads ``<name>``); parts not listed (the eyelashes, the helper layers) keep all of theirs. The
face and the head keep the most: the camera frames them, the expressions move the face and the fox's ears are
made of the head (below a quarter they lose their tips); the inside of the mouth, seen only through the lips,
keeps the least. Measured against the full mesh: the face's surface within 1.4 mm (0.12 mm on average), the
teeth and gums within 6 mm, for a frame about 10% faster in the window on software GL than with the first
level (which kept 0.35 of the face, 0.2 of the mouth's inside, 0.3 of the eyeballs and 0.5 of their sockets)."""


def _part_key(part: str) -> str:
    return part.removesuffix("_left").removesuffix("_right")


def _find(parent: list[int], i: int) -> int:
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:
        parent[i], i = root, parent[i]
    return root


def _normal(p: list[tuple[float, float, float]], tri: tuple[int, int, int]) -> tuple[float, float, float]:
    (ax, ay, az), (bx, by, bz), (cx, cy, cz) = p[tri[0]], p[tri[1]], p[tri[2]]
    ux, uy, uz, vx, vy, vz = bx - ax, by - ay, bz - az, cx - ax, cy - ay, cz - az
    nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    s = (nx * nx + ny * ny + nz * nz) ** 0.5 or 1e-300
    return nx / s, ny / s, nz / s


def _replay(points: np.ndarray, tris: np.ndarray, collapses: np.ndarray, min_cos: float = 0.3) -> np.ndarray:
    """Replay ``collapses`` (i0, i1: i1 merged into i0) on ``tris`` as half-edge collapses, skipping any that
    would turn a remaining triangle by more than ``acos(min_cos)`` (a fold the optimal placement avoided but
    keeping i0 where it is would not), and return the triangles left."""
    pts = [tuple(p) for p in np.asarray(points, dtype=np.float64).tolist()]
    live = [tuple(tri) for tri in np.asarray(tris, dtype=np.int64).tolist()]
    alive = [True] * len(live)
    around: list[set[int]] = [set() for _ in range(len(points))]
    for j, tri in enumerate(live):
        for i in tri:
            around[i].add(j)
    parent = list(range(len(pts)))
    for i0, i1 in np.asarray(collapses, dtype=np.int64).tolist():
        r0, r1 = _find(parent, i0), _find(parent, i1)
        if r0 == r1:
            continue
        moved, gone = [], []
        for j in around[r1]:
            tri = live[j]
            if r0 in tri:
                gone.append(j)
                continue
            new = tuple(r0 if i == r1 else i for i in tri)
            n0, n1 = _normal(pts, tri), _normal(pts, new)
            if n0[0] * n1[0] + n0[1] * n1[1] + n0[2] * n1[2] < min_cos:
                break
            moved.append((j, new))
        else:
            parent[r1] = r0
            for j in gone:
                alive[j] = False
                for i in live[j]:
                    around[i].discard(j)
            for j, new in moved:
                live[j] = new
                around[r0].add(j)
            around[r1].clear()
    out = np.array([tri for j, tri in enumerate(live) if alive[j]], dtype=np.int64).reshape(-1, 3)
    # two triangles left on the same three vertices (a sliver folded shut) draw once
    _, first = np.unique(np.sort(out, axis=1), axis=0, return_index=True)
    return out[np.sort(first)]


def decimate(
    vertices: np.ndarray,
    triangles: np.ndarray,
    parts: Mapping[str, tuple[int, int]],
    keep: Mapping[str, float] | None = None,
) -> np.ndarray:
    """The triangles (T', 3) of a level of detail of a rig face, over the same vertex indices.

    ``vertices`` (V, 3) is the rest face, ``triangles`` (T, 3) its triangles and ``parts`` the inclusive vertex
    range of each part; ``keep`` gives the share of a part's triangles to keep (default :data:`LOD_KEEP`).
    Triangles that join two parts are kept as they are: their vertices lie on the parts' borders, which stay.
    """
    import fast_simplification

    keep = LOD_KEEP if keep is None else keep
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    done = np.zeros(len(t), dtype=bool)
    out = []
    for part, (a, b) in parts.items():
        inside = np.all((t >= a) & (t <= b), axis=1) & ~done
        done |= inside
        share = float(keep.get(part, keep.get(_part_key(part), 1.0)))
        tris = t[inside]
        if share >= 1.0 or len(tris) < 64:
            out.append(tris)
            continue
        local = tris - a
        _, _, collapses = fast_simplification.simplify(
            v[a : b + 1], local, target_reduction=1.0 - share, preserve_border=True, return_collapses=True
        )
        merged = _replay(v[a : b + 1], local, np.asarray(collapses, dtype=np.int64).reshape(-1, 2))
        out.append(merged + a)
    out.append(t[~done])
    return np.concatenate(out).astype(np.int64)


def _closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The closest point to each ``p`` (N, 3) on its triangle ``a, b, c`` (N, 3 each), by the triangle's regions
    (Ericson, Real-Time Collision Detection, 5.1.5), vectorised."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    denom = np.where(np.abs(va + vb + vc) > 1e-300, va + vb + vc, 1e-300)
    v, w = vb / denom, vc / denom
    out = a + ab * v[:, None] + ac * w[:, None]  # inside the face
    with np.errstate(divide="ignore", invalid="ignore"):
        regions = [
            (vc <= 0) & (d1 >= 0) & (d3 <= 0),
            a + ab * np.nan_to_num(d1 / (d1 - d3))[:, None],  # edge ab
            (vb <= 0) & (d2 >= 0) & (d6 <= 0),
            a + ac * np.nan_to_num(d2 / (d2 - d6))[:, None],  # edge ac
            (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0),
            b + (c - b) * np.nan_to_num((d4 - d3) / ((d4 - d3) + (d5 - d6)))[:, None],  # edge bc
            (d6 >= 0) & (d5 <= d6),
            c,
            (d3 >= 0) & (d4 <= d3),
            b,
            (d1 <= 0) & (d2 <= 0),
            a,
        ]
    for mask, point in zip(regions[::2], regions[1::2], strict=True):
        out = np.where(mask[:, None], point, out)
    return out


def surface_error(vertices: np.ndarray, full: np.ndarray, lod: np.ndarray, candidates: int = 8) -> np.ndarray:
    """How far each vertex of the full mesh's triangles ``full`` lies from the level of detail's surface ``lod``
    (per vertex of ``vertices``, in their units; 0 for vertices no triangle uses): what the level costs in shape.
    The distance is to the nearest of the ``candidates`` triangles whose centres are nearest."""
    from scipy.spatial import cKDTree

    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(lod, dtype=np.int64).reshape(-1, 3)
    used = np.unique(np.asarray(full, dtype=np.int64))
    err = np.zeros(len(v))
    if not len(t) or not len(used):
        return err
    k = min(candidates, len(t))
    _, near = cKDTree(v[t].mean(axis=1)).query(v[used], k=k)
    near = np.asarray(near).reshape(len(used), k)
    p = np.repeat(v[used], k, axis=0)
    tri = t[near.ravel()]
    q = _closest_on_triangles(p, v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]])
    err[used] = np.linalg.norm(p - q, axis=1).reshape(len(used), k).min(axis=1)
    return err


def write_lod(path: str | Path, triangles: np.ndarray, keep: Mapping[str, float] | None = None) -> Path:
    """Write a level of detail's ``triangles`` (and the shares it kept, for the record) to ``path``."""
    path = Path(path)
    about = json.dumps(
        {"keep": dict(LOD_KEEP if keep is None else keep), "made_by": "python -m puppet.render.lod"}
    )
    np.savez_compressed(path, triangles=np.asarray(triangles, dtype=np.int32), about=np.array(about))
    return path


def main(argv: list[str] | None = None) -> int:
    """``python -m puppet.render.lod [-o PATH]``: make the shipped rig's level of detail and write it."""
    from puppet.face.rig import LOD_SUFFIX, RIG_FILE, FaceRig
    from puppet.resources import data_path

    parser = argparse.ArgumentParser(prog="python -m puppet.render.lod", description=main.__doc__)
    default = data_path(Path(RIG_FILE).stem + LOD_SUFFIX)
    parser.add_argument("-o", "--output", type=Path, default=default, help=f"where to write (default {default})")
    args = parser.parse_args(argv)
    rig = FaceRig.load(data_path(RIG_FILE))
    write_lod(args.output, decimate(rig.neutral, rig.triangles, rig.parts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
