"""Exports of a take, chosen by the output file's extension, so a performance can leave the studio.

``.csv`` writes the coefficients themselves (``time,pc1,...,pck``); ``.trc`` and ``.c3d`` reconstruct the marker
trajectories through the face model, so a take goes back into motion-capture pipelines; ``.glb`` writes a glTF 2.0
binary with the subdivided face as a mesh, the components as morph targets and the take as their weights
animation, which opens in Blender and three.js; ``.mp4`` renders the take offscreen, one face or two side by side.
One module a format; :func:`export_take` dispatches by extension.
"""

from __future__ import annotations

from pathlib import Path

from puppet.export.sampling import check_model
from puppet.face.model import FaceModel
from puppet.takes.take import Take

EXPORT_FORMATS: dict[str, str] = {
    ".csv": "coefficients in sigma, one row a frame: time,pc1,...,pck",
    ".trc": "marker trajectories (Motion Analysis TRC), reconstructed through the face model",
    ".c3d": "marker trajectories (C3D), reconstructed through the face model",
    ".glb": "glTF 2.0 binary: the face mesh, its components as morph targets, the take as a weights animation",
    ".mp4": "H.264 video of the rendered take: the captured face and the new face, or the captured face alone",
}
"""The extensions :func:`export_take` writes, and what each holds."""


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
