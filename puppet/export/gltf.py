"""The take as a glTF 2.0 binary: the face as a morph-target mesh in metres, the take as its weights animation.

Every morph weight is in [0, 1]: Blender's glTF importer clamps weights to each shape key's slider range, [0, 1]
by default (glTF-Blender-IO issue 1364), so a file with other weights plays differently there than in three.js
or Unity. A model on the rig exports the rig's head and its ARKit-named expression shapes with the take's rig
weights; any other model exports each component as a positive and a negative target scaled to the take's range.
The rig's weights are clipped to [0, 1] as a blendshape character's are, so the head in the file can differ from
the studio's unclipped PCA reconstruction where the take pushes a weight below 0 (on the default performance by
0.64 mm at the worst vertex of a frame on average over its 1,628 frames, 4.5 mm at the worst frame).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from puppet.export.sampling import check_model
from puppet.face.model import FaceModel
from puppet.progress import progress as progress_bar
from puppet.takes.take import Take

if TYPE_CHECKING:
    from puppet.face.rig import FaceRig

METRES_PER_UNIT: dict[str, float] = {"mm": 1e-3, "cm": 1e-2, "dm": 1e-1, "m": 1.0, "in": 0.0254, "ft": 0.3048}
"""Length units a model may be in, in metres: glTF is always in metres, so the face is scaled by this."""


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("facepuppet")
    except PackageNotFoundError:
        return "(source checkout)"


def _metres(model: FaceModel) -> tuple[str, float]:
    return _metres_of(str(model.metadata.get("units") or "mm"))


def _metres_of(units: str) -> tuple[str, float]:
    try:
        return units, METRES_PER_UNIT[units.strip().lower()]
    except KeyError:
        raise ValueError(
            f"the face model is in {units!r}, which cannot be scaled to glTF's metres; known units: "
            f"{', '.join(METRES_PER_UNIT)}"
        ) from None


class _BinaryBuilder:
    """The GLB's one binary buffer, grown a bufferView and an accessor at a time (4-byte aligned)."""

    def __init__(self, gltf) -> None:
        self.gltf = gltf
        self.parts: list[bytes] = []
        self.size = 0

    def accessor(
        self,
        array: np.ndarray,
        kind: str,
        target: int | None = None,
        bounds: bool = False,
        name: str | None = None,
    ) -> int:
        """Add ``array`` (float32, uint16 or uint32) as a tightly packed view and an accessor; returns its index.
        ``kind`` is the glTF type (SCALAR, VEC3); ``bounds`` adds min/max, computed from the stored values."""
        import pygltflib as g

        array = np.ascontiguousarray(array)
        component = {np.float32: g.FLOAT, np.uint16: g.UNSIGNED_SHORT, np.uint32: g.UNSIGNED_INT}[array.dtype.type]
        width = {"SCALAR": 1, "VEC3": 3}[kind]
        flat = array.reshape(-1, width)
        data = flat.tobytes()
        self.gltf.bufferViews.append(
            g.BufferView(buffer=0, byteOffset=self.size, byteLength=len(data), target=target)
        )
        pad = (-len(data)) % 4
        self.parts.append(data + b"\x00" * pad)
        self.size += len(data) + pad
        acc = g.Accessor(
            bufferView=len(self.gltf.bufferViews) - 1,
            componentType=component,
            count=len(flat),
            type=kind,
            name=name,
        )
        if bounds:
            acc.min = [_json_number(v) for v in flat.min(axis=0)]
            acc.max = [_json_number(v) for v in flat.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1

    def finish(self) -> bytes:
        import pygltflib as g

        blob = b"".join(self.parts)
        self.gltf.buffers = [g.Buffer(byteLength=len(blob))]
        return blob


def _json_number(v: np.generic) -> float | int:
    """A stored value as JSON: a float32 converts to float64 exactly, so min/max match the data bit for bit."""
    return int(v) if np.issubdtype(type(v), np.integer) else float(v)


def _fast_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit area-weighted vertex normals (+Z where a vertex has no triangle), float64, summed with bincount (the
    rig's 57 shapes each need their own, so this is the export's hot loop)."""
    v = np.asarray(vertices, dtype=np.float64)
    t = triangles
    fn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    out = np.empty_like(v)
    flat = t.ravel()
    for j in range(3):
        out[:, j] = np.bincount(flat, weights=np.repeat(fn[:, j], 3), minlength=len(v))
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    lost = norm[:, 0] < 1e-30
    out[lost] = (0.0, 0.0, 1.0)
    norm[lost] = 1.0
    return out / norm


RIG_TARGET_NAMES = "the rig's shape names: ARKit's raw values (eyeBlink_L, jawOpen) for ARKit's shapes"
"""How a rig glb's morph targets are named (``extras.targetNames``): exactly the rig's shape names
(``FaceModel.rig_names``), which for the shipped ICT head are ARKit's own string raw values (``eyeBlink_L``,
``jawOpen``, ``mouthSmile_R``: 49 of its 57), with ``browInnerUp_L``/``_R`` and ``cheekPuff_L``/``_R`` the two
halves of ARKit's unsplit shapes and ``cheekRaiser_L``/``_R``, ``PupilDilate_L``/``_R`` the kit's own;
:func:`puppet.capture.arkit.rig_targets` maps an ARKit name in any spelling onto them."""


@dataclass(eq=False)
class MorphFace:
    """A take as a glb carries it: a rest surface and morph targets in metres, animated by weights in [0, 1].

    ``kind`` is ``"rig"`` (a model with a rig: the rig's head, its expression shapes as targets named by
    :data:`RIG_TARGET_NAMES`, the take's rig weights) or ``"components"`` (any other model: each component split
    into ``pcN+`` = max(c_N) s_N e_N and ``pcN-`` = min(c_N) s_N e_N over the take, weighted c/max or c/min),
    so that every importer, including those that clamp weights to [0, 1] (Blender), shows the same face.
    ``rest`` (V, 3) and ``targets`` (R, V, 3) are float64 metres, ``triangles`` (T, 3), ``weights`` (N, R)
    float32 in [0, 1]; ``markers`` (M, 3) and ``marker_targets`` (R, M, 3) the model's markers moved by the same
    targets; ``rig_vertices`` the rig vertex each vertex is (the rig's hidden helper layers left out), ``scales``
    (k, 2) the sigma of each component's ``+`` and ``-`` target.
    """

    kind: str
    rest: np.ndarray
    triangles: np.ndarray
    targets: np.ndarray
    names: list[str]
    weights: np.ndarray
    markers: np.ndarray
    marker_targets: np.ndarray
    marker_names: list[str]
    units: str
    scale: float
    rig_vertices: np.ndarray | None = None
    scales: np.ndarray | None = None

    def surface(self, weights: np.ndarray) -> np.ndarray:
        """(V, 3) float64 metres: the surface as an engine blends it, ``rest + weights @ targets``."""
        w = np.asarray(weights, dtype=np.float64)
        return self.rest + np.tensordot(w, self.targets, axes=(0, 0))


def shipped_rig_of(model: FaceModel) -> FaceRig | None:
    """The shipped rig (:func:`puppet.face.rig.load_rig`) when ``model`` is a face on it (its rig weights name the
    rig's shapes and reproduce its geometry: mean and components), else None (a marker face, a bound mesh, the
    fox, whose geometry is its own)."""
    if not model.has_rig or (model.metadata or {}).get("kind") != "mesh":
        return None
    from puppet.face.rig import load_rig

    rig = load_rig()
    if model.rig_names != list(rig.names) or model.dim != 3 * rig.n_vertices:
        return None
    deltas = rig.deltas.reshape(rig.n_shapes, -1).astype(np.float64)
    tol = 1e-4 * max(1.0, float(np.abs(rig.neutral).max()))
    mean = rig.neutral.astype(np.float64).ravel() + model.rig_mean @ deltas
    if np.abs(mean - model.mean).max() > tol:
        return None
    moved = (model.stddev[:, None] * model.components) - model.rig_components @ deltas
    return rig if np.abs(moved).max() <= tol else None


def _hidden_vertices(parts: dict) -> np.ndarray:
    """The rig vertices of its parts that are never drawn (:data:`puppet.render.paint.RIG_PARTS` ``hidden``)."""
    from puppet.render.paint import RIG_PARTS

    out = []
    for name, (first, last) in parts.items():
        if RIG_PARTS.get(str(name).removesuffix("_left").removesuffix("_right"), "skin") == "hidden":
            out.append(np.arange(int(first), int(last) + 1))
    return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)


def _rig_face(take: Take, model: FaceModel, rig: FaceRig) -> MorphFace:
    units, scale = _metres_of(str(rig.units))
    parts = (model.metadata.get("rig") or {}).get("parts") or rig.parts
    keep = np.ones(rig.n_vertices, dtype=bool)
    keep[_hidden_vertices(dict(parts))] = False
    tris = np.asarray(rig.triangles, dtype=np.int64)
    tris = tris[keep[tris].all(axis=1)]
    used = np.zeros(rig.n_vertices, dtype=bool)
    used[tris.ravel()] = True
    kept = np.flatnonzero(used)
    new_index = np.full(rig.n_vertices, -1, dtype=np.int64)
    new_index[kept] = np.arange(len(kept))
    marker_map = (model.metadata.get("rig") or {}).get("markers") or {}
    if isinstance(marker_map, dict):
        marker_names, marker_verts = list(marker_map), [int(v) for v in marker_map.values()]
    else:
        marker_verts = [int(v) for v in marker_map]
        marker_names = list(model.names)[: len(marker_verts)]
    mv = np.asarray(marker_verts, dtype=np.int64)
    neutral = rig.neutral.astype(np.float64) * scale
    deltas = rig.deltas.astype(np.float64) * scale
    weights = model.rig_weights(np.asarray(take.coeffs, dtype=np.float64)).astype(np.float32)
    return MorphFace(
        kind="rig",
        rest=neutral[kept],
        triangles=new_index[tris],
        targets=deltas[:, kept],
        names=list(rig.names),
        weights=np.clip(weights, 0.0, 1.0),
        markers=neutral[mv],
        marker_targets=deltas[:, mv],
        marker_names=marker_names,
        units=units,
        scale=scale,
        rig_vertices=kept,
    )


def split_coefficients(coeffs: np.ndarray, limits: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Each component's coefficients split into two weights in [0, 1]: returns ``scales`` (k, 2), the sigma of the
    ``+`` and ``-`` targets (the take's max and min of c_i; where the take never goes that way, +-``limits``, so
    the target still shows the direction), and ``weights`` (N, 2k) float32, ``pc1+, pc1-, pc2+, ...``:
    c/max for c > 0 and c/min for c < 0, so ``w+ * max + w- * min == c``. Blender clamps weights to [0, 1]."""
    c = np.atleast_2d(np.asarray(coeffs, dtype=np.float64))
    k = c.shape[1]
    lim = np.full(k, 3.0) if limits is None else np.asarray(limits, dtype=np.float64).reshape(k)
    lim = np.where(np.isfinite(lim) & (lim > 0), lim, 1.0)
    hi = c.max(axis=0) if len(c) else np.zeros(k)
    lo = c.min(axis=0) if len(c) else np.zeros(k)
    scales = np.stack([np.where(hi > 0, hi, lim), np.where(lo < 0, lo, -lim)], axis=1)
    weights = np.empty((len(c), 2 * k), dtype=np.float64)
    weights[:, 0::2] = np.where(c > 0, c / scales[:, 0], 0.0)
    weights[:, 1::2] = np.where(c < 0, c / scales[:, 1], 0.0)
    return scales, np.clip(weights, 0.0, 1.0).astype(np.float32)


def _component_face(take: Take, model: FaceModel, levels: int) -> MorphFace:
    from puppet.render.mesh import FaceMesh

    units, scale = _metres(model)
    mesh = FaceMesh.from_model(model, levels=levels)
    basis = mesh.surface_basis().astype(np.float64) * scale  # (k + 1, V, 3): components, then the mean
    mbasis = mesh.wire_basis().astype(np.float64) * scale
    scales, weights = split_coefficients(take.coeffs, model.limits)
    per = scales.reshape(-1)[:, None, None]  # pc1+, pc1-, pc2+, ...
    names = [f"pc{i + 1}{s}" for i in range(model.k) for s in "+-"]
    wire_names = list(model.names)
    if mesh.marker_vertices is not None:  # a bound mesh: its markers are the vertices they were bound to
        wire_names = [str(n) for n in (model.metadata.get("mesh") or {}).get("markers") or []]
    return MorphFace(
        kind="components",
        rest=basis[-1],
        triangles=np.asarray(mesh.triangles, dtype=np.int64),
        targets=np.repeat(basis[:-1], 2, axis=0) * per,
        names=names,
        weights=weights,
        markers=mbasis[-1],
        marker_targets=np.repeat(mbasis[:-1], 2, axis=0) * per,
        marker_names=wire_names,
        units=units,
        scale=scale,
        scales=scales,
    )


def morph_face(take: Take, model: FaceModel, levels: int = 2) -> MorphFace:
    """The take as morph targets and weights in [0, 1] (:class:`MorphFace`), as :func:`build_gltf` writes it: the
    rig's head and shapes for a model on the shipped rig (:func:`shipped_rig_of`), else the model's surface at
    ``levels`` with each component split into a ``+`` and a ``-`` target (:func:`split_coefficients`)."""
    check_model(take, model)
    rig = shipped_rig_of(model)
    return _rig_face(take, model, rig) if rig is not None else _component_face(take, model, levels)


def build_gltf(take: Take, model: FaceModel, levels: int = 2, markers: bool = True):
    """The take as a glTF 2.0 document and its binary buffer: ``(pygltflib.GLTF2, bytes)``.

    The face (:func:`morph_face`) is a mesh whose POSITION is the rest surface and whose morph targets carry
    POSITION and NORMAL deltas (``extras.targetNames``): for a model on the rig, the head with the rig's
    expression shapes (ARKit-named, :data:`RIG_TARGET_NAMES`) and the take's rig weights; otherwise the mean face
    with each component as a ``pcN+`` and a ``pcN-`` target. Every weight is in [0, 1], so importers that clamp
    (Blender) play what the others do. The take is one LINEAR sampler from its times to those weights. The
    markers are a second node of points with the same targets and the same animation. Lengths are in metres;
    +Y is up, as in the model.
    """
    import pygltflib as g

    check_model(take, model)
    if take.n_frames == 0:
        raise ValueError("the take has no frames")
    times = take.times.astype(np.float32)
    offset = 0.0
    if times[0] < 0:  # glTF keys start at or after zero
        offset = float(-take.times[0])
        times = (take.times + offset).astype(np.float32)
    if take.n_frames > 1 and np.any(np.diff(times) <= 0):
        raise ValueError(
            "the take's times must increase strictly (after rounding to float32) for a glTF animation"
        )
    face = morph_face(take, model, levels)
    n_targets = len(face.names)
    mean = face.rest.astype(np.float32)
    tris = face.triangles
    index_type = np.uint16 if len(mean) <= 0xFFFF else np.uint32

    gltf = g.GLTF2(
        asset=g.Asset(version="2.0", generator=f"facepuppet {_version()}"),
        scene=0,
        accessors=[],
        bufferViews=[],
        meshes=[],
        nodes=[],
        materials=[
            g.Material(
                name="skin",
                pbrMetallicRoughness=g.PbrMetallicRoughness(
                    baseColorFactor=[0.85, 0.68, 0.58, 1.0], metallicFactor=0.0, roughnessFactor=0.6
                ),
                doubleSided=True,
            ),
        ],
    )
    bin_ = _BinaryBuilder(gltf)

    position = bin_.accessor(mean, "VEC3", g.ARRAY_BUFFER, bounds=True, name="face rest")
    rest_normals = _fast_normals(face.rest, tris)
    normal = bin_.accessor(rest_normals.astype(np.float32), "VEC3", g.ARRAY_BUFFER, name="face normals")
    indices = bin_.accessor(
        tris.astype(index_type).ravel(), "SCALAR", g.ELEMENT_ARRAY_BUFFER, name="face triangles"
    )
    targets = []
    for i, name in enumerate(face.names):
        delta = face.targets[i]
        moved_normals = _fast_normals(face.rest + delta, tris)
        targets.append(
            {
                "POSITION": bin_.accessor(delta.astype(np.float32), "VEC3", g.ARRAY_BUFFER, True, f"face {name}"),
                "NORMAL": bin_.accessor(
                    (moved_normals - rest_normals).astype(np.float32),
                    "VEC3",
                    g.ARRAY_BUFFER,
                    name=f"normals {name}",
                ),
            }
        )
    face_extras: dict = {"targetNames": list(face.names)}
    gltf.meshes.append(
        g.Mesh(
            name="face",
            primitives=[
                g.Primitive(
                    attributes=g.Attributes(POSITION=position, NORMAL=normal),
                    indices=indices,
                    mode=g.TRIANGLES,
                    material=0,
                    targets=targets,
                )
            ],
            weights=[0.0] * n_targets,
            extras=face_extras,
        )
    )
    gltf.nodes.append(g.Node(name="face", mesh=0))
    animated = [0]

    if markers and len(face.markers):
        gltf.materials.append(
            g.Material(
                name="marker",
                pbrMetallicRoughness=g.PbrMetallicRoughness(
                    baseColorFactor=[0.9, 0.15, 0.1, 1.0], metallicFactor=0.0, roughnessFactor=0.5
                ),
            )
        )
        mpos = bin_.accessor(face.markers.astype(np.float32), "VEC3", g.ARRAY_BUFFER, True, "marker rest")
        mtargets = [
            {
                "POSITION": bin_.accessor(
                    face.marker_targets[i].astype(np.float32), "VEC3", g.ARRAY_BUFFER, True, f"marker {name}"
                )
            }
            for i, name in enumerate(face.names)
        ]
        marker_extras: dict = {"targetNames": list(face.names)}
        if len(face.marker_names) == len(face.markers):
            marker_extras["markerNames"] = list(face.marker_names)
        gltf.meshes.append(
            g.Mesh(
                name="markers",
                primitives=[
                    g.Primitive(
                        attributes=g.Attributes(POSITION=mpos), mode=g.POINTS, material=1, targets=mtargets
                    )
                ],
                weights=[0.0] * n_targets,
                extras=marker_extras,
            )
        )
        gltf.nodes.append(g.Node(name="markers", mesh=1))
        animated.append(1)

    key_times = bin_.accessor(times, "SCALAR", bounds=True, name="take times")
    key_weights = bin_.accessor(face.weights.ravel(), "SCALAR", name="take weights")
    slate = take.slate or "take"
    if face.kind == "rig":
        what = "the take's rig shape weights in [0, 1], rig_mean + c @ rig_components clipped"
    else:
        what = "each component split in two: pcN+ = c/max(c), pcN- = c/min(c), in [0, 1]"
    gltf.animations = [
        g.Animation(
            name=slate,
            samplers=[g.AnimationSampler(input=key_times, output=key_weights, interpolation=g.ANIM_LINEAR)],
            channels=[
                g.AnimationChannel(sampler=0, target=g.AnimationChannelTarget(node=n, path="weights"))
                for n in animated
            ],
            extras={"rate": take.rate, "frames": take.n_frames, "weights": what},
        )
    ]
    root = g.Node(name=f"facepuppet {slate}", children=list(animated))
    gltf.nodes.append(root)
    scene_extras: dict = {
        "units": "m",
        "model_units": face.units,
        "scale_to_metres": face.scale,
        "up": "+Y",
        "model_sha256": model.hash(),
        "slate": take.slate,
        "rate": take.rate,
        "time_offset": offset,
        "morph_targets": face.kind,
    }
    if face.kind == "rig":
        scene_extras["target_names"] = RIG_TARGET_NAMES
    else:
        scene_extras["subdivision_levels"] = int(levels)  # the rig's head is never subdivided
        scene_extras["target_sigma"] = [[float(a), float(b)] for a, b in face.scales]
    gltf.scenes = [g.Scene(name=slate, nodes=[len(gltf.nodes) - 1], extras=scene_extras)]
    blob = bin_.finish()
    gltf.set_binary_blob(blob)
    return gltf, blob


def write_glb(
    take: Take, path: str | Path, model: FaceModel, levels: int = 2, markers: bool = True, progress: bool = False
) -> Path:
    """Write the take as a glTF 2.0 binary (``.glb``, see :func:`build_gltf`) for Blender, three.js, Unity and
    the like: the face as a morph-target mesh in metres, animated by the take with weights in [0, 1]."""
    path = Path(path)
    with progress_bar(2, f"{path.name} (building)", enabled=progress, verb="exporting") as bar:
        gltf, _ = build_gltf(take, model, levels=levels, markers=markers)
        bar.advance()
        bar.stage(f"{path.name} (writing)")
        path.write_bytes(b"".join(gltf.save_to_bytes()))
        bar.stage(path.name)
    return path
