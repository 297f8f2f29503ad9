"""Driving an arbitrary mesh by the markers: bind each marker to a mesh vertex, then spread the markers' motion
over the mesh with a thin-plate-spline interpolation precomputed as one linear operator.

``W`` (V x M) takes a marker displacement field ``d`` (M, 3) to the mesh's own displacement ``W @ d`` (in the
mesh's frame: the binding's ``frame`` turns marker-frame motion into mesh-frame motion). Its rows are the
thin-plate-spline RBF (degree-1 polynomial, so affine fields are reproduced exactly) interpolating the identity,
scaled by a smooth falloff to zero for vertices far from every bound marker (skull, back of the head), which stay
rigid. :func:`mesh_model` then turns a face model into one over the mesh vertices, so the run time is the same
blend of ``k`` components.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from puppet.capture.clean import umeyama
from puppet.errors import name_list
from puppet.face.model import FaceModel, ModelError

RIGID_FROM = 20.0
"""Distance (marker units, mm) to the nearest bound marker up to which a vertex follows the markers fully."""

RIGID_TO = 45.0
"""Distance (marker units, mm) from which a vertex stays rigid; in between its motion fades out smoothly."""


def _load_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and fan-triangulated faces of an OBJ, in the file's own vertex order (trimesh splits vertices
    at texture seams, which would break a correspondence file's vertex indices)."""
    verts: list[list[float]] = []
    faces: list[tuple[int, int, int]] = []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if line.startswith("v "):
                verts.append([float(t) for t in line.split()[1:4]])
            elif line.startswith("f "):
                idx = [int(t.split("/")[0]) for t in line.split()[1:]]
                idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
                faces += [(idx[0], idx[j], idx[j + 1]) for j in range(1, len(idx) - 1)]
    return np.asarray(verts, dtype=np.float64).reshape(-1, 3), np.asarray(faces, dtype=np.int64).reshape(-1, 3)


def load_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """A mesh's vertices (V, 3) float64 and triangles (F, 3): OBJ read directly (vertex order kept, polygons
    fan-triangulated), PLY, glTF and the rest through trimesh (scenes concatenated, quads triangulated)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such mesh file")
    if path.suffix.lower() == ".obj":
        return _load_obj(path)
    import trimesh

    mesh = trimesh.load(path, force="mesh", process=False)
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


def vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit per-vertex normals, the area-weighted mean of the incident face normals (zero where none)."""
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    fn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    out = np.zeros_like(v)
    for j in range(3):
        np.add.at(out, t[:, j], fn)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, norm, out=np.zeros_like(out), where=norm > 0)


def largest_component(n_vertices: int, faces: np.ndarray) -> np.ndarray:
    """Indices of the vertices of the largest connected piece of the mesh (the skin of a head that also
    carries eyeballs, teeth and a mouth cavity)."""
    f = np.asarray(faces, dtype=np.int64)
    rows = f[:, [0, 1, 2]].ravel()
    cols = f[:, [1, 2, 0]].ravel()
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_vertices, n_vertices))
    _, labels = connected_components(graph, directed=False)
    used = np.zeros(n_vertices, dtype=bool)
    used[f.ravel()] = True
    counts = np.bincount(labels[used], minlength=labels.max() + 1)
    return np.flatnonzero((labels == np.argmax(counts)) & used)


def similarity_from_pairs(
    pairs: Mapping[str, Sequence[float] | np.ndarray], markers_neutral: np.ndarray, names: Sequence[str]
) -> tuple[float, np.ndarray, np.ndarray]:
    """The similarity ``marker = s R p + t`` (Umeyama, no reflection) best taking mesh points ``p`` onto the
    named neutral markers, from at least three ``marker name -> mesh point`` pairs."""
    if len(pairs) < 3:
        raise ValueError(f"need at least 3 landmark pairs to align a mesh, got {len(pairs)}")
    where = {n: i for i, n in enumerate(names)}
    unknown = [n for n in pairs if n not in where]
    if unknown:
        raise KeyError(f"unknown landmark markers: {name_list(unknown)}")
    src = np.array([np.asarray(p, dtype=np.float64) for p in pairs.values()])
    dst = np.asarray(markers_neutral, dtype=np.float64)[[where[n] for n in pairs]]
    try:
        return umeyama(src, dst)
    except ValueError:
        raise ValueError("landmark points on the mesh all coincide") from None


@dataclass(eq=False)
class MeshBinding:
    """A mesh bound to the markers: its neutral ``vertices`` (V, 3) and ``faces``, the bound vertex of each
    marker, the operator ``weights`` W (V, M) with its falloff ``rigidity`` (V,) in [0, 1] (1: follows fully),
    and ``frame`` (3x3), taking a marker-frame displacement row to the mesh frame (``R / s`` of the alignment)."""

    vertices: np.ndarray
    faces: np.ndarray
    bound: np.ndarray
    weights: np.ndarray
    falloff: np.ndarray
    frame: np.ndarray
    names: list[str]

    def displace(self, marker_displacement: np.ndarray) -> np.ndarray:
        """The mesh's displacement (V, 3) for a marker displacement field (M, 3) in marker units and frame."""
        return self.weights @ (np.asarray(marker_displacement, dtype=np.float64) @ self.frame)


def _falloff(dist: np.ndarray, r0: float, r1: float) -> np.ndarray:
    """1 up to ``r0``, 0 from ``r1``, a smoothstep in between."""
    if r1 <= r0:
        return (dist <= r0).astype(np.float64)
    t = np.clip((dist - r0) / (r1 - r0), 0.0, 1.0)
    return 1.0 - t * t * (3.0 - 2.0 * t)


def bind_markers(
    mesh_vertices: np.ndarray,
    mesh_faces: np.ndarray,
    markers_neutral: np.ndarray,
    correspondence: Mapping[str, int] | None = None,
    names: Sequence[str] | None = None,
    landmarks: Mapping[str, int | Sequence[float]] | None = None,
    rigid_from: float = RIGID_FROM,
    rigid_to: float = RIGID_TO,
) -> MeshBinding:
    """Bind the markers to a mesh and precompute W.

    With ``correspondence`` (marker name -> vertex index, every marker) those vertices are used and the frame is
    fitted from them. Otherwise ``landmarks`` (marker name -> vertex index or mesh point, three or more) align
    the mesh to the neutral markers by a similarity, and each marker takes the nearest vertex (a KD-tree over
    the vertices of the mesh's largest connected piece; nearest vertex, not nearest surface point, so the
    bound point is a real vertex that W reproduces exactly). ``rigid_from``/``rigid_to`` are in marker units.
    """
    verts = np.asarray(mesh_vertices, dtype=np.float64)
    faces = np.asarray(mesh_faces, dtype=np.int64)
    markers = np.asarray(markers_neutral, dtype=np.float64)
    m = len(markers)
    names = list(names) if names is not None else [f"M{i + 1}" for i in range(m)]
    if len(names) != m:
        raise ValueError(f"{len(names)} names for {m} markers")
    if correspondence is not None:
        missing = [n for n in names if n not in correspondence]
        if missing:
            raise ValueError(f"correspondence lacks markers: {name_list(missing)}")
        bound = np.array([int(correspondence[n]) for n in names], dtype=np.int64)
        if bound.min() < 0 or bound.max() >= len(verts):
            raise ValueError("correspondence vertex index out of range")
        scale, rot, _ = similarity_from_pairs(dict(zip(names, verts[bound], strict=True)), markers, names)
    else:
        if not landmarks:
            raise ValueError("bind_markers needs a correspondence or landmark pairs to align the mesh")
        pairs = {
            n: (verts[int(p)] if np.ndim(p) == 0 else np.asarray(p, dtype=np.float64))
            for n, p in landmarks.items()
        }
        scale, rot, shift = similarity_from_pairs(pairs, markers, names)
        candidates = largest_component(len(verts), faces) if len(faces) else np.arange(len(verts))
        aligned = verts[candidates] * scale @ rot.T + shift
        from scipy.spatial import cKDTree  # here: scipy.spatial is slow to import

        _, nearest = cKDTree(aligned).query(markers)
        bound = candidates[nearest]
    if len(np.unique(bound)) != m:
        dup = [names[i] for i in range(m) if np.sum(bound == bound[i]) > 1]
        raise ValueError(f"several markers bound to one vertex ({name_list(dup)}): give a correspondence")
    centres = verts[bound]
    from scipy.interpolate import RBFInterpolator  # here: scipy.interpolate is slow to import

    rbf = RBFInterpolator(centres, np.eye(m), kernel="thin_plate_spline", degree=1)
    weights = rbf(verts)
    weights[bound] = np.eye(m)  # exact at the centres (the solve leaves ~1e-12 there)
    from scipy.spatial import cKDTree  # here: scipy.spatial is slow to import

    dist, _ = cKDTree(centres).query(verts)
    fall = _falloff(dist * scale, rigid_from, rigid_to)
    weights *= fall[:, None]
    return MeshBinding(verts, faces, bound, weights, fall, rot / scale, names)


def mesh_model(model: FaceModel, binding: MeshBinding) -> FaceModel:
    """The face model over the mesh's vertices: mean the mesh's neutral, each component the mesh's displacement
    for that component's marker motion (over the same stddev), so the same coefficients drive the mesh."""
    m = model.dim // 3
    where = {n: i for i, n in enumerate(model.names)}
    try:
        order = np.array([where[n] for n in binding.names], dtype=np.int64)
    except KeyError as exc:
        raise ValueError(f"the model lacks bound marker {exc.args[0]!r}") from None
    comps = model.components.reshape(model.k, m, 3)[:, order]
    mapped = np.einsum("vm,kmj,jl->kvl", binding.weights, comps, binding.frame, optimize=True)
    meta = copy.deepcopy(model.metadata)
    meta["kind"] = "mesh"
    marks = model.mean.reshape(m, 3)[order]
    scale, rot, shift = similarity_from_pairs(
        dict(zip(binding.names, binding.vertices[binding.bound], strict=True)), marks, binding.names
    )
    meta["mesh"] = {
        "n_vertices": int(len(binding.vertices)),
        "bound": binding.bound.tolist(),
        "markers": binding.names,
        "faces": np.asarray(binding.faces, dtype=np.int64).reshape(-1, 3).tolist(),
        # the similarity p -> s R p + t that best takes the mesh onto the model's neutral markers (for display)
        "to_markers": {"scale": scale, "rotation": rot.tolist(), "shift": shift.tolist()},
    }
    meta["derived_from"] = meta.get("derived_from") or {"source": meta.get("source"), "model_sha256": model.hash()}
    meta.pop("names", None)
    meta.pop("layout", None)
    meta.pop("links", None)
    return FaceModel(
        binding.vertices.reshape(-1).copy(),
        mapped.reshape(model.k, -1),
        model.stddev.copy(),
        model.explained_variance_ratio.copy(),
        meta,
        None if model.limits is None else model.limits.copy(),
        model.max_norm,
    )


MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".stl", ".off")
"""File suffixes read as a mesh (by ``facepuppet retarget``; anything else is a capture)."""


def read_marker_map(path: str | Path, what: str) -> dict:
    """A JSON object ``{"MARKER": ...}`` from ``path`` (a correspondence or landmarks file); a ModelError naming
    the file when it is missing or not one."""
    import json

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ModelError(f"{path}: no such {what} file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelError(f"{path}: not a JSON {what} file: {exc}") from None
    if not isinstance(data, dict) or not data:
        raise ModelError(f'{path}: a {what} file is a JSON object {{"MARKER": ...}}, one entry a marker')
    return data


def bind_mesh_file(
    model: FaceModel,
    mesh_path: str | Path,
    correspondence: str | Path | None = None,
    landmarks: str | Path | None = None,
) -> tuple[FaceModel, MeshBinding, int, int]:
    """Bind the mesh file at ``mesh_path`` to ``model``'s markers by a correspondence or a landmarks file and
    return the mesh face, its binding and the mesh's vertex and triangle counts. Every failure is a ModelError
    naming the file and what to give instead."""
    target = Path(mesh_path)
    try:
        verts, faces = load_mesh(target)
    except FileNotFoundError:
        raise ModelError(f"{target}: no such mesh file") from None
    except Exception as exc:  # trimesh raises many kinds on a bad file
        raise ModelError(f"{target}: cannot read the mesh: {exc}") from None
    corr = read_marker_map(correspondence, "correspondence") if correspondence else None
    lms = read_marker_map(landmarks, "landmarks") if landmarks else None
    names = model.names
    if corr is None and lms is None:
        raise ModelError(
            f"{target}: a mesh needs --correspondence FILE.json (every marker's vertex index, "
            '{"NOSE_TIP": 4, ...}) or --landmarks FILE.json (three or more markers, each a vertex index or '
            f"an [x, y, z] point on the mesh) to be bound; the model's markers are {', '.join(names[:6])}, ..."
        )
    try:
        if corr is not None:
            corr = {str(k): int(v) for k, v in corr.items()}
        binding = bind_markers(
            verts, faces, model.mean.reshape(-1, 3), correspondence=corr, names=names, landmarks=lms
        )
        face = mesh_model(model, binding)
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"{target}: cannot bind the markers: {exc.args[0] if exc.args else exc}") from None
    face.metadata["source_mesh"] = target.name
    return face, binding, len(verts), len(faces)
