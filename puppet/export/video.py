"""Video out: the one H.264 encoder, and a take rendered offscreen through it."""

from __future__ import annotations

from pathlib import Path

from puppet.export.sampling import check_model, frames_at
from puppet.face.faces import default_new_face
from puppet.face.model import FaceModel
from puppet.takes.take import Take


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
    _, coeffs, rate = frames_at(take, fps)
    other = None if single else (right if right is not None else default_new_face(model))
    if other is not None and other.k != model.k:
        raise ValueError(f"the right face has {other.k} components but the take's model has {model.k}")
    with OffscreenStudio(size, left=model, right=other, levels=levels) as studio:
        return studio.render_video(path, coeffs, fps=rate, progress=progress)
