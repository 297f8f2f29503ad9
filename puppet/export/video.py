"""Video out: the one H.264 encoder, a take rendered offscreen through it, and a render that stops cleanly.

A long render can be stopped: inside :class:`StopSignals`, Ctrl+C (SIGINT) and SIGTERM ask the frame loop to
stop before its next frame, the encoder is closed as at a normal end (ffmpeg writes the index, so the partial MP4
plays), and :class:`Interrupted` says how many frames the file holds.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from puppet.export.sampling import check_model, frames_at
from puppet.face.faces import default_new_face
from puppet.face.model import FaceModel
from puppet.takes.take import Take


class Interrupted(KeyboardInterrupt):
    """A render or an export stopped by Ctrl+C (SIGINT) or SIGTERM.

    A KeyboardInterrupt, so code that lets Ctrl+C through lets this through too. ``status`` is the exit status
    the command ends with: 128 + the signal (130 for SIGINT, 143 for SIGTERM), as a shell reports a process the
    signal ended. A video render fills in ``path``, ``frames`` (the frames the finished file holds), ``total``
    (the frames asked for) and ``fps``.
    """

    def __init__(
        self,
        signum: int = signal.SIGINT,
        path: str | Path | None = None,
        frames: int = 0,
        total: int = 0,
        fps: float = 0.0,
    ) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)
        self.path = None if path is None else Path(path)
        self.frames, self.total, self.fps = int(frames), int(total), float(fps)

    @property
    def status(self) -> int:
        return 128 + self.signum

    def summary(self) -> str:
        """The one line a command says: ``interrupted: x.mp4 holds N frames (S s) of M`` (or, stopped before
        the first frame, ``interrupted: x.mp4 not written (0 frames of M)``)."""
        if not self.frames:
            return f"interrupted: {self.path} not written (0 frames of {self.total})"
        seconds = self.frames / self.fps if self.fps > 0 else 0.0
        return f"interrupted: {self.path} holds {self.frames} frames ({seconds:.2f} s) of {self.total}"


class StopSignals:
    """For the duration of a ``with`` block, Ctrl+C (SIGINT) and SIGTERM ask the work to stop.

    The handler only notes the signal: the frame loop calls :meth:`check` between frames, which raises
    :class:`Interrupted`, so no signal lands inside a write to ffmpeg (an exception there kills ffmpeg and leaves
    a file without its index). A second Ctrl+C raises KeyboardInterrupt at once (the way out of a stuck
    encoder). With ``immediate`` the first signal raises :class:`Interrupted` wherever the code is, for work
    with no loop to check from. The old handlers come back at the end of the block; off the main thread (where
    Python cannot set handlers) nothing is installed and :meth:`check` never raises.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, immediate: bool = False) -> None:
        self.immediate = immediate
        self.signum: int | None = None
        self._old: dict[int, object] = {}

    @property
    def requested(self) -> bool:
        return self.signum is not None

    def _handle(self, signum: int, _frame: object) -> None:
        if self.immediate:
            self.signum = signum
            raise Interrupted(signum)
        if self.signum == signal.SIGINT and signum == signal.SIGINT:
            raise KeyboardInterrupt
        if self.signum is None:
            self.signum = signum

    def check(self) -> None:
        """Raise :class:`Interrupted` when a signal asked the work to stop."""
        if self.signum is not None:
            raise Interrupted(self.signum)

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old.clear()


def video_plan(path: str | Path, frames: int, fps: float) -> str:
    """The line said before a long render:
    ``rendering x.mp4: N frames at F fps (S s of video); Ctrl+C stops early, keeping a playable file``."""
    return (
        f"rendering {path}: {frames} frames at {fps:g} fps ({frames / fps:.2f} s of video); "
        "Ctrl+C stops early, keeping a playable file"
    )


def write_video(
    path: str | Path,
    size: tuple[int, int],
    fps: float,
    n: int,
    frame_at: Callable[[int], np.ndarray],
    progress: bool = True,
    quality: float = 8.0,
    on_frame: Callable[[int], None] | None = None,
) -> Path:
    """Write the ``n`` frames ``frame_at(i)`` draws ((H, W, 3) uint8 of ``size``) to an H.264 MP4 at ``fps``,
    with a progress bar (with its ETA; plain lines when stderr is no terminal); ``on_frame(i)`` runs after frame
    i is written. Ctrl+C or SIGTERM stops before the next frame: the file is finished (it plays, with the frames
    written so far) and :class:`Interrupted` is raised with its count. Returns the path."""
    from puppet.progress import progress as progress_bar

    if n <= 0:
        raise ValueError("no frames to render")
    path = Path(path)
    out = None
    try:
        with (
            StopSignals() as stop,
            VideoWriter(path, size, fps, quality) as out,
            progress_bar(n, path.name, enabled=progress, verb="rendering", unit="frames", log_every=10.0) as bar,
        ):
            for i in range(n):
                stop.check()
                out.write(frame_at(i))
                if on_frame is not None:
                    on_frame(i)
                bar.advance()
    except Interrupted as exc:
        done = 0 if out is None else out.frames
        if not done:
            path.unlink(missing_ok=True)  # ffmpeg given no frame leaves a file that does not play
        raise Interrupted(exc.signum, path, done, n, fps) from None
    return path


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
    ``on_frame(i, coefficients)`` is called as each frame is rendered (live senders). Stopped by Ctrl+C or
    SIGTERM, the file is finished with the frames so far and :class:`Interrupted` is raised
    (:func:`write_video`)."""
    frames = np.atleast_2d(np.asarray(coeff_frames, dtype=np.float64))
    if not len(frames):
        raise ValueError("no frames to render")
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    sent = None if on_frame is None else (lambda i: on_frame(i, frames[i]))
    return write_video(
        path, studio.size, fps, len(frames), lambda i: studio.render(frames[i], mode, markers),
        progress=progress, quality=quality, on_frame=sent,
    )  # fmt: skip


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
    captured face beside ``right`` (default: :func:`default_new_face`), or alone with ``single``. Stopped by
    Ctrl+C or SIGTERM, the file plays with the frames so far and :class:`Interrupted` says how many."""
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
