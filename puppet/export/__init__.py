"""Exports of a take, chosen by the output file's extension, so a performance can leave the studio.

``.csv`` writes the coefficients themselves (``time,pc1,...,pck``), or with the ``livelinkface`` dialect the
take's 52 ARKit weights in the Live Link Face app's layout, for Unreal's and MotionBuilder's importers; ``.trc``
and ``.c3d`` reconstruct the marker trajectories through the face model, so a take goes back into motion-capture
pipelines; ``.glb`` writes a glTF 2.0 binary with the face as a mesh (the rig's head and its ARKit-named
shapes, or the subdivided face with each component as a ``+`` and a ``-`` target) and the take as their weights
animation, every weight in [0, 1], which Blender, three.js and Unity play alike; ``.mp4`` renders the take
offscreen, one face or two side by side. One module a format; :func:`export_take` dispatches by extension and
dialect (:data:`EXPORT_DIALECTS`).
"""

from __future__ import annotations

from pathlib import Path

from puppet.export.sampling import check_model
from puppet.face.model import FaceModel
from puppet.takes.take import Take

EXPORT_FORMATS: dict[str, str] = {
    ".csv": "coefficients in sigma, one row a frame: time,pc1,...,pck (--as livelinkface: Live Link Face CSV)",
    ".trc": "marker trajectories (Motion Analysis TRC), reconstructed through the face model",
    ".c3d": "marker trajectories (C3D), reconstructed through the face model",
    ".glb": "glTF 2.0 binary: the face mesh, its morph targets (ARKit-named rig shapes, or pcN+/pcN-), "
    "the take as their weights animation, weights in [0, 1]",
    ".mp4": "H.264 video of the rendered take: the captured face and the new face, or the captured face alone",
}
"""The extensions :func:`export_take` writes, and what each holds."""

EXPORT_DIALECTS: dict[str, dict[str, str]] = {
    ".csv": {
        "coeffs": "the coefficients in sigma, time,pc1,...,pck (the default)",
        "livelinkface": "Live Link Face CSV: timecodes, the 52 ARKit weights and head and eye rotations (zeros), "
        "for Unreal's and MotionBuilder's Live Link Face importers; needs a model with a rig",
    },
}
"""The extensions that hold more than one layout (``--as``), each dialect and what it holds; the first is the
default."""


def dialect_of(path: str | Path, dialect: str | None = None) -> str | None:
    """The dialect an export to ``path`` writes: ``dialect`` checked against the extension's
    (:data:`EXPORT_DIALECTS`), else the extension's default; None for an extension with one layout. A dialect
    the extension does not have is a ValueError naming the ones it has."""
    ext = Path(path).suffix.lower()
    known = EXPORT_DIALECTS.get(ext)
    if dialect is None:
        return next(iter(known)) if known else None
    name = dialect.strip().lower()
    if known and name in known:
        return name
    if not known:
        raise ValueError(
            f"{Path(path).name}: {ext or 'no extension'} has one layout; --as {dialect} is not for it"
        )
    raise ValueError(f"{Path(path).name}: no {ext} dialect {dialect!r}; known: {', '.join(known)}")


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
    dialect: str | None = None,
) -> Path:
    """Export ``take`` to ``path`` in the format its extension names (see :data:`EXPORT_FORMATS`); returns the
    path. ``right``, ``single``, ``fps`` and ``size`` shape the video; ``levels`` the subdivision of the glTF
    mesh and of the rendered surface; ``dialect`` picks the layout of an extension that has several
    (:data:`EXPORT_DIALECTS`: ``livelinkface`` for ``.csv``). An unknown extension is a ValueError naming the
    known ones."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in EXPORT_FORMATS:
        what = f"extension {ext!r}" if ext else "no extension"
        raise ValueError(f"{path.name}: cannot export to {what}; known: {', '.join(EXPORT_FORMATS)}")
    layout = dialect_of(path, dialect)
    check_model(take, model)
    if layout == "livelinkface":
        from puppet.export.livelink import write_livelinkface

        return write_livelinkface(take, path, model, progress=progress)
    if ext == ".csv":
        from puppet.export.coeffs_csv import write_coeffs_csv

        return write_coeffs_csv(take, path, progress=progress)
    if ext in (".trc", ".c3d"):
        from puppet.export.markers import write_markers

        return write_markers(take, path, model, progress=progress)
    if ext == ".glb":
        from puppet.export.gltf import write_glb

        if right is not None and right.metadata.get("kind") == "mesh":
            # a retargeted mesh face: its own surface, driven by the same coefficients
            return write_glb(take, path, right, levels=levels, progress=progress)
        return write_glb(take, path, model, levels=levels, progress=progress)
    from puppet.export.video import write_mp4

    return write_mp4(take, path, model, right, fps, levels, single, progress, size)
