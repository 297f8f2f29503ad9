"""Exports of a take, chosen by the output file's extension, so a performance can leave the studio.

``.csv`` writes the coefficients themselves (``time,pc1,...,pck``); ``.trc`` and ``.c3d`` reconstruct the marker
trajectories through the face model, so a take goes back into motion-capture pipelines; ``.glb`` writes a glTF 2.0
binary with the subdivided face as a mesh, the components as morph targets and the take as their weights
animation, which opens in Blender and three.js; ``.mp4`` renders the take offscreen, one face or two side by side.
``facepuppet export TAKE --to FILE`` (:func:`add_export_command`) runs any of them from the command line.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from puppet.capture.capture import Capture
from puppet.face.model import FaceModel
from puppet.live.stage import default_new_face
from puppet.takes.take import Take

__all__ = [
    "EXPORT_FORMATS",
    "METRES_PER_UNIT",
    "add_export_command",
    "build_gltf",
    "check_model",
    "default_new_face",
    "export_take",
    "is_uniform",
    "sample_take",
    "take_capture",
    "write_coeffs_csv",
    "write_glb",
    "write_markers",
    "write_mp4",
]

EXPORT_FORMATS: dict[str, str] = {
    ".csv": "coefficients in sigma, one row a frame: time,pc1,...,pck",
    ".trc": "marker trajectories (Motion Analysis TRC), reconstructed through the face model",
    ".c3d": "marker trajectories (C3D), reconstructed through the face model",
    ".glb": "glTF 2.0 binary: the face mesh, its components as morph targets, the take as a weights animation",
    ".mp4": "H.264 video of the rendered take: the captured face and the new face, or the captured face alone",
}
"""The extensions :func:`export_take` writes, and what each holds."""

METRES_PER_UNIT: dict[str, float] = {"mm": 1e-3, "cm": 1e-2, "dm": 1e-1, "m": 1.0, "in": 0.0254, "ft": 0.3048}
"""Length units a model may be in, in metres: glTF is always in metres, so the face is scaled by this."""

_UNIFORM_TOLERANCE = 1e-3
"""A take is on its frame grid when every time is within this fraction of a period of ``t0 + i / rate``."""


# ---------------------------------------------------------------------------------------------------- helpers
def check_model(take: Take, model: FaceModel) -> None:
    """Raise ValueError when ``take`` was not made with ``model``: a different number of components, or a
    recorded ``model_sha256`` that is neither the model's hash nor the hash of the model it was derived from (a
    new face or a retargeted mesh drives with the same coefficients), since the export would be garbage."""
    if take.k != model.k:
        raise ValueError(f"the take has {take.k} coefficients a frame but the face model has {model.k} components")
    recorded = take.metadata.get("model_sha256")
    made_from = (model.metadata.get("derived_from") or {}).get("model_sha256")
    if recorded and str(recorded) not in (model.hash(), made_from):
        raise ValueError(
            f"the take was recorded with face model {recorded} but this model is {model.hash()}; "
            "export it with the model it was made with (--model MODEL.npz)"
        )


def is_uniform(take: Take, rate: float | None = None) -> bool:
    """True when the take's times lie on the grid ``t0 + i / rate`` (default: the take's rate), within a
    thousandth of a period, so its frames can be written as they are to a fixed-rate format."""
    rate = take.rate if rate is None else float(rate)
    if take.n_frames <= 1:
        return True
    grid = take.times[0] + np.arange(take.n_frames) / rate
    return bool(np.max(np.abs(take.times - grid)) <= _UNIFORM_TOLERANCE / rate)


def sample_take(take: Take, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """The take resampled at ``fps``: times ``t0 + i / fps`` over its duration (float64) and the coefficients
    linearly interpolated between its frames ((n, k) float32), as a fixed-rate video or capture needs."""
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    if take.n_frames == 0:
        raise ValueError("the take has no frames")
    n = max(1, int(round(take.duration * fps)))
    t = take.times[0] + np.arange(n) / fps
    src = take.times
    if take.n_frames == 1:
        return t, np.repeat(take.coeffs, n, axis=0)
    t_in = np.clip(t, src[0], src[-1])
    hi = np.clip(np.searchsorted(src, t_in, side="right"), 1, take.n_frames - 1)
    lo = hi - 1
    span = src[hi] - src[lo]
    w = np.divide(t_in - src[lo], span, out=np.zeros_like(t_in), where=span > 0)[:, None]
    c = take.coeffs.astype(np.float64)
    return t, ((1.0 - w) * c[lo] + w * c[hi]).astype(np.float32)


def _frames_at(take: Take, fps: float | None) -> tuple[np.ndarray, np.ndarray, float]:
    """(times, coeffs, fps) on a fixed grid: the take's own frames when they are on the grid of ``fps``
    (default: the take's rate), else the take sampled at that rate."""
    rate = take.rate if fps is None else float(fps)
    if is_uniform(take, rate):
        times = take.times[0] + np.arange(take.n_frames) / rate
        return times, take.coeffs, rate
    times, coeffs = sample_take(take, rate)
    return times, coeffs, rate


class _Bar:
    """A rich progress bar on stderr, or nothing; ``advance(n)`` moves it and ``stage(text)`` relabels it."""

    def __init__(self, progress: object | None, task: object | None) -> None:
        self._progress, self._task = progress, task

    def advance(self, n: float = 1) -> None:
        if self._progress is not None:
            self._progress.advance(self._task, n)

    def stage(self, text: str) -> None:
        if self._progress is not None:
            self._progress.update(self._task, description=text)


@contextmanager
def _bar(on: bool, total: float, description: str) -> Iterator[_Bar]:
    if not on:
        yield _Bar(None, None)
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("[bold]exporting[/] {task.description}"),
        BarColumn(),
        TaskProgressColumn(),
        TimeElapsedColumn(),
        console=Console(stderr=True),
    ) as progress:
        task = progress.add_task(description, total=total)
        yield _Bar(progress, task)
        progress.update(task, completed=total)


# ---------------------------------------------------------------------------------------------------- CSV
def write_coeffs_csv(take: Take, path: str | Path, progress: bool = False) -> Path:
    """Write the take's coefficients as CSV, ``time,pc1,...,pck`` with one row a frame (``%.9g``, which keeps
    every float32 coefficient exactly), for spreadsheets and other tools."""
    path = Path(path)
    header = ",".join(["time"] + [f"pc{i + 1}" for i in range(take.k)])
    chunk = 4096
    with open(path, "w", encoding="utf-8", newline="") as fh, _bar(progress, take.n_frames, path.name) as bar:
        fh.write(header + "\n")
        for start in range(0, take.n_frames, chunk):
            stop = min(start + chunk, take.n_frames)
            rows = np.empty((stop - start, take.k + 1), dtype=np.float64)
            rows[:, 0] = take.times[start:stop]
            rows[:, 1:] = take.coeffs[start:stop]
            np.savetxt(fh, rows, fmt="%.9g", delimiter=",")
            bar.advance(stop - start)
    return path


# ---------------------------------------------------------------------------------------------------- markers
def take_capture(take: Take, model: FaceModel) -> Capture:
    """The take's marker trajectories as a Capture: each frame reconstructed in float64 through ``model``, with
    the model's marker names and units, at the take's rate (sampled at that rate when its times are off the
    grid, since TRC and C3D store a fixed rate)."""
    check_model(take, model)
    if take.n_frames == 0:
        raise ValueError("the take has no frames")
    times, coeffs, rate = _frames_at(take, None)
    frames = model.reconstruct(coeffs.astype(np.float64), dtype=np.float64).reshape(len(coeffs), -1, 3)
    units = str(model.metadata.get("units") or "mm")
    meta = {"slate": take.slate, "model_sha256": model.hash()}
    return Capture(frames, model.names, rate, units=units, start_time=float(times[0]), meta=meta)


def write_markers(take: Take, path: str | Path, model: FaceModel, progress: bool = False) -> Path:
    """Write the take's reconstructed marker trajectories as TRC or C3D (by the extension of ``path``)."""
    from puppet.capture.formats import write_capture

    path = Path(path)
    with _bar(progress, 2, f"{path.name} (reconstructing)") as bar:
        capture = take_capture(take, model)
        bar.advance()
        bar.stage(f"{path.name} (writing)")
        write_capture(capture, path)
        bar.stage(path.name)
    return path


# ---------------------------------------------------------------------------------------------------- glTF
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
    with _bar(progress, 2, f"{path.name} (building)") as bar:
        gltf, _ = build_gltf(take, model, levels=levels, markers=markers)
        bar.advance()
        bar.stage(f"{path.name} (writing)")
        path.write_bytes(b"".join(gltf.save_to_bytes()))
        bar.stage(path.name)
    return path


# ---------------------------------------------------------------------------------------------------- video
def write_mp4(
    take: Take,
    path: str | Path,
    model: FaceModel,
    right: FaceModel | None = None,
    fps: float | None = None,
    levels: int = 2,
    single: bool = False,
    progress: bool = True,
    size: tuple[int, int] = (1280, 720),
) -> Path:
    """Render the take offscreen to an H.264 MP4 at the take's rate (or ``fps``, sampling the take): the
    captured face beside ``right`` (default: :func:`default_new_face`), or alone with ``single``."""
    from puppet.render.offscreen import OffscreenStudio

    check_model(take, model)
    if take.n_frames == 0:
        raise ValueError("the take has no frames")
    _, coeffs, rate = _frames_at(take, fps)
    other = None if single else (right if right is not None else default_new_face(model))
    if other is not None and other.k != model.k:
        raise ValueError(f"the right face has {other.k} components but the take's model has {model.k}")
    with OffscreenStudio(size, left=model, right=other, levels=levels) as studio:
        return studio.render_video(path, coeffs, fps=rate, progress=progress)


# ---------------------------------------------------------------------------------------------------- dispatch
def export_take(
    take: Take,
    path: str | Path,
    model: FaceModel,
    right: FaceModel | None = None,
    fps: float | None = None,
    levels: int = 2,
    single: bool = False,
    progress: bool = True,
    *,
    size: tuple[int, int] = (1280, 720),
) -> Path:
    """Export ``take`` to ``path`` in the format its extension names (see :data:`EXPORT_FORMATS`); returns the
    path. ``right``, ``single``, ``fps`` and ``size`` shape the video; ``levels`` the subdivision of the glTF
    mesh and of the rendered surface. An unknown extension is a ValueError naming the known ones."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in EXPORT_FORMATS:
        what = f"extension {ext!r}" if ext else "no extension"
        raise ValueError(f"{path.name}: cannot export to {what}; known: {', '.join(EXPORT_FORMATS)}")
    check_model(take, model)
    if ext == ".csv":
        return write_coeffs_csv(take, path, progress=progress)
    if ext in (".trc", ".c3d"):
        return write_markers(take, path, model, progress=progress)
    if ext == ".glb":
        if right is not None and right.metadata.get("kind") == "mesh":
            # a retargeted mesh face: its own surface, driven by the same coefficients
            return write_glb(take, path, right, levels=levels, progress=progress)
        return write_glb(take, path, model, levels=levels, progress=progress)
    return write_mp4(take, path, model, right, fps, levels, single, progress, size)


# ---------------------------------------------------------------------------------------------------- command
def _size_arg(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, e.g. 1280x720, got {text!r}") from None
    return w, h


def add_export_command(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``facepuppet export TAKE --to FILE`` on an argparse subparsers object; returns its parser."""
    p = subparsers.add_parser(
        "export",
        help="export a recorded take: coefficients (.csv), markers (.trc, .c3d), glTF (.glb) or video (.mp4)",
        description="Export a recorded take in the format the output's extension names: "
        + "; ".join(f"{ext} {what}" for ext, what in EXPORT_FORMATS.items())
        + ".",
    )
    p.add_argument("take", metavar="TAKE", help="the recorded take to export")
    p.add_argument("--to", required=True, metavar="FILE", help="output file: .csv, .trc, .c3d, .glb or .mp4")
    p.add_argument("--model", metavar="MODEL.npz", help="face model (default: the session's, from the capture)")
    p.add_argument(
        "--face", metavar="FACE.npz",
        help="the new face beside it in a video (default: the fox); for .glb, a retargeted mesh face to export",
    )  # fmt: skip
    p.add_argument("--fps", type=float, help="frame rate of a video (default: the take's rate)")
    p.add_argument("--single", action="store_true", help="a video of the captured face alone")
    p.add_argument("--levels", type=int, default=2, help="surface subdivision level for .glb and .mp4 (default 2)")
    p.add_argument("--size", type=_size_arg, default=(1280, 720), help="video pixels, WIDTHxHEIGHT (1280x720)")
    p.set_defaults(func=cmd_export)
    return p


def _load_take(path: str) -> Take:
    """The take at ``path``, read by :func:`puppet.journal.load_take` (a separate module, imported here)."""
    from puppet.cli.main import CLIError

    try:
        from puppet.takes.journal import load_take
    except ModuleNotFoundError as exc:
        if exc.name != f"{__package__}.journal":
            raise
        raise CLIError(
            "cannot read takes: this facepuppet has no take journal (puppet.journal); update it to export takes"
        ) from None
    return load_take(path)


def cmd_export(args: argparse.Namespace) -> int:
    """``facepuppet export``: load the take and the model, check they belong together, write the file."""
    from rich.console import Console

    from puppet.capture.capture import CaptureError
    from puppet.cli.main import CLIError
    from puppet.face.model import ModelError

    out = Path(args.to)
    if out.suffix.lower() not in EXPORT_FORMATS:
        what = repr(out.suffix) if out.suffix else "(no extension)"
        raise CLIError(f"{out}: unknown export format {what}; known: {', '.join(EXPORT_FORMATS)}")
    if not Path(args.take).exists():
        raise CLIError(f"{args.take}: no such take")
    take = _load_take(args.take)
    if args.model:
        model = FaceModel.load(args.model)
    else:
        from puppet.live.stage import load_session

        model = load_session().model
    right = FaceModel.load(args.face) if args.face else None
    try:
        check_model(take, model)
        path = export_take(
            take, out, model, right=right, fps=args.fps, levels=args.levels, single=args.single, size=args.size
        )
    except (CaptureError, ModelError):
        raise
    except ValueError as exc:
        raise CLIError(f"{args.take}: {exc}") from None
    except RuntimeError as exc:  # RenderError: no OpenGL context for a video
        raise CLIError(f"cannot export {out.name}: {exc}") from None
    Console(highlight=False).print(
        f"{path}: {take.n_frames} frames, {take.duration:.2f} s, {take.k} components ({take.slate or 'take'})"
    )
    return 0
