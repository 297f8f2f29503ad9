"""Video out: the one H.264 encoder, and a take rendered offscreen through it."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from puppet.export.sampling import check_model, frames_at
from puppet.face.faces import default_new_face
from puppet.face.model import FaceModel
from puppet.takes.take import Take


class VideoWriter:
    """The one H.264 encoder (imageio-ffmpeg's ffmpeg, yuv420p): RGB frames in, an MP4 out.

    Odd sizes are padded by one pixel at the edge (4:2:0 needs even sizes); ``-bitexact`` makes the same frames
    the same file; ``-movflags +faststart`` moves the index (the ``moov`` atom) in front of the frames when the
    file is finished, so a browser or a player starts a file it streams without reading to its end. Use as a
    context manager, or call :meth:`close`.
    """

    def __init__(self, path: str | Path, size: tuple[int, int], fps: float, quality: float = 8.0) -> None:
        import imageio_ffmpeg

        if fps <= 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.path = Path(path)
        self.size = (int(size[0]), int(size[1]))
        w, h = self.size
        self.padded = (w + w % 2, h + h % 2)
        pw, ph = self.padded
        block = 16 if pw % 16 == 0 and ph % 16 == 0 else 2
        params = ["-bitexact"]
        if self.path.suffix.lower() in (".mp4", ".m4v", ".mov"):
            params += ["-movflags", "+faststart"]
        self._writer = imageio_ffmpeg.write_frames(
            str(self.path), (pw, ph), fps=fps, codec="libx264", pix_fmt_in="rgb24", pix_fmt_out="yuv420p",
            quality=quality, macro_block_size=block, ffmpeg_log_level="error", output_params=params,
        )  # fmt: skip
        self._writer.send(None)
        self.frames = 0

    def write(self, image: np.ndarray) -> None:
        """Append one (H, W, 3) uint8 frame of this writer's size."""
        w, h = self.size
        pw, ph = self.padded
        if (pw, ph) != (w, h):
            image = np.pad(image, ((0, ph - h), (0, pw - w), (0, 0)), mode="edge")
        self._writer.send(np.ascontiguousarray(image))
        self.frames += 1

    def close(self) -> None:
        """Finish the file (ffmpeg writes its index, then moves it to the front)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def render_video(
    studio,
    path: str | Path,
    coeff_frames: np.ndarray,
    fps: float = 30.0,
    progress: bool = True,
    mode: str = "surface",
    markers: bool = False,
    quality: float = 8.0,
    on_frame: Callable[[int, np.ndarray], None] | None = None,
) -> Path:
    """Render every row of ``coeff_frames`` (N, k) with an offscreen ``studio``
    (:class:`~puppet.render.offscreen.OffscreenStudio`) into an H.264 MP4 at ``fps``; returns the path.
    ``on_frame(i, coefficients)`` is called as each frame is rendered (live senders)."""
    from puppet.progress import progress as progress_bar

    frames = np.atleast_2d(np.asarray(coeff_frames, dtype=np.float64))
    if not len(frames):
        raise ValueError("no frames to render")
    path = Path(path)
    with (
        VideoWriter(path, studio.size, fps, quality) as out,
        progress_bar(len(frames), path.name, enabled=progress, verb="rendering", unit="frames") as bar,
    ):
        for i, c in enumerate(frames):
            out.write(studio.render(c, mode, markers))
            if on_frame is not None:
                on_frame(i, c)
            bar.advance()
    return path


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
        return render_video(studio, path, coeffs, fps=rate, progress=progress)
