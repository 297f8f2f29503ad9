"""The take as a glTF 2.0 binary: the face as a morph-target mesh in metres, the take as its weights animation."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from puppet.export.sampling import check_model
from puppet.face.model import FaceModel
from puppet.progress import progress as progress_bar
from puppet.takes.take import Take

METRES_PER_UNIT: dict[str, float] = {"mm": 1e-3, "cm": 1e-2, "dm": 1e-1, "m": 1.0, "in": 0.0254, "ft": 0.3048}
"""Length units a model may be in, in metres: glTF is always in metres, so the face is scaled by this."""


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("facepuppet")
    except PackageNotFoundError:
        return "(source checkout)"


def _metres(model: FaceModel) -> tuple[str, float]:
    units = str(model.metadata.get("units") or "mm")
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


def _unit_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Unit per-vertex normals of the surface in float32 (+Z where a vertex has no triangle), as glTF asks."""
    from puppet.render.mesh import vertex_normals

    n = vertex_normals(vertices, triangles)
    lost = np.linalg.norm(n, axis=1) < 0.5
    n[lost] = (0.0, 0.0, 1.0)
    return (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)


def build_gltf(take: Take, model: FaceModel, levels: int = 2, markers: bool = True):
    """The take as a glTF 2.0 document and its binary buffer: ``(pygltflib.GLTF2, bytes)``.

    The face surface (:class:`~puppet.render.mesh.FaceMesh` at ``levels``) is a mesh whose POSITION is the mean
    face and whose k morph targets are the subdivided components ``s_i e_i`` (``extras.targetNames`` pc1..pck);
    the take is one LINEAR sampler from its times to its coefficients, driving the mesh's weights. The markers
    are a second node of points with the same targets and the same animation. Lengths are scaled from the
    model's units to metres; +Y is up, as in the model.
    """
    import pygltflib as g

    from puppet.render.mesh import FaceMesh

    check_model(take, model)
    if take.n_frames == 0:
        raise ValueError("the take has no frames")
    units, scale = _metres(model)
    times = take.times.astype(np.float32)
    offset = 0.0
    if times[0] < 0:  # glTF keys start at or after zero
        offset = float(-take.times[0])
        times = (take.times + offset).astype(np.float32)
    if take.n_frames > 1 and np.any(np.diff(times) <= 0):
        raise ValueError(
            "the take's times must increase strictly (after rounding to float32) for a glTF animation"
        )
    coeffs = np.ascontiguousarray(take.coeffs, dtype=np.float32)
    names = [f"pc{i + 1}" for i in range(model.k)]

    mesh = FaceMesh.from_model(model, levels=levels)
    basis = mesh.surface_basis().astype(np.float64) * scale  # (k + 1, V, 3): components, then the mean
    mean = basis[-1].astype(np.float32)
    tris = np.asarray(mesh.triangles, dtype=np.int64)
    index_type = np.uint16 if mesh.n_vertices <= 0xFFFF else np.uint32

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

    position = bin_.accessor(mean, "VEC3", g.ARRAY_BUFFER, bounds=True, name="face mean")
    normal = bin_.accessor(_unit_normals(mean, tris), "VEC3", g.ARRAY_BUFFER, name="face normals")
    indices = bin_.accessor(
        tris.astype(index_type).ravel(), "SCALAR", g.ELEMENT_ARRAY_BUFFER, name="face triangles"
    )
    targets = [
        {"POSITION": bin_.accessor(basis[i].astype(np.float32), "VEC3", g.ARRAY_BUFFER, True, f"face {names[i]}")}
        for i in range(model.k)
    ]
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
            weights=[0.0] * model.k,
            extras={"targetNames": names},
        )
    )
    gltf.nodes.append(g.Node(name="face", mesh=0))
    animated = [0]

    if markers:
        gltf.materials.append(
            g.Material(
                name="marker",
                pbrMetallicRoughness=g.PbrMetallicRoughness(
                    baseColorFactor=[0.9, 0.15, 0.1, 1.0], metallicFactor=0.0, roughnessFactor=0.5
                ),
            )
        )
        mbasis = mesh.wire_basis().astype(np.float64) * scale  # (k + 1, M, 3)
        mpos = bin_.accessor(mbasis[-1].astype(np.float32), "VEC3", g.ARRAY_BUFFER, True, "marker mean")
        mtargets = [
            {
                "POSITION": bin_.accessor(
                    mbasis[i].astype(np.float32), "VEC3", g.ARRAY_BUFFER, True, f"marker {names[i]}"
                )
            }
            for i in range(model.k)
        ]
        gltf.meshes.append(
            g.Mesh(
                name="markers",
                primitives=[
                    g.Primitive(
                        attributes=g.Attributes(POSITION=mpos), mode=g.POINTS, material=1, targets=mtargets
                    )
                ],
                weights=[0.0] * model.k,
                extras={"targetNames": names, "markerNames": list(model.names)},
            )
        )
        gltf.nodes.append(g.Node(name="markers", mesh=1))
        animated.append(1)

    key_times = bin_.accessor(times, "SCALAR", bounds=True, name="take times")
    key_weights = bin_.accessor(coeffs.ravel(), "SCALAR", name="take coefficients")
    slate = take.slate or "take"
    gltf.animations = [
        g.Animation(
            name=slate,
            samplers=[g.AnimationSampler(input=key_times, output=key_weights, interpolation=g.ANIM_LINEAR)],
            channels=[
                g.AnimationChannel(sampler=0, target=g.AnimationChannelTarget(node=n, path="weights"))
                for n in animated
            ],
            extras={"rate": take.rate, "frames": take.n_frames, "weights": "coefficients in sigma"},
        )
    ]
    root = g.Node(name=f"facepuppet {slate}", children=list(animated))
    gltf.nodes.append(root)
    gltf.scenes = [
        g.Scene(
            name=slate,
            nodes=[len(gltf.nodes) - 1],
            extras={
                "units": "m",
                "model_units": units,
                "scale_to_metres": scale,
                "up": "+Y",
                "model_sha256": model.hash(),
                "slate": take.slate,
                "rate": take.rate,
                "time_offset": offset,
                "subdivision_levels": int(levels),
            },
        )
    ]
    blob = bin_.finish()
    gltf.set_binary_blob(blob)
    return gltf, blob


def write_glb(
    take: Take, path: str | Path, model: FaceModel, levels: int = 2, markers: bool = True, progress: bool = False
) -> Path:
    """Write the take as a glTF 2.0 binary (``.glb``, see :func:`build_gltf`) for Blender, three.js and the
    like: the face as a morph-target mesh in metres, animated by the take."""
    path = Path(path)
    with progress_bar(2, f"{path.name} (building)", enabled=progress, verb="exporting") as bar:
        gltf, _ = build_gltf(take, model, levels=levels, markers=markers)
        bar.advance()
        bar.stage(f"{path.name} (writing)")
        path.write_bytes(b"".join(gltf.save_to_bytes()))
        bar.stage(path.name)
    return path
