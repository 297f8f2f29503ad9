"""The studio and its pictures: perform (the window, or a video headless) and render.

``--frame`` and ``--coeffs`` mean one thing in every command that takes them (``render``, ``render --window``,
``perform``), worked out once by :func:`pose_from`: ``--frame N`` is the capture frame (a picture shows it; a video
and the window start there); ``--coeffs`` given with ``--frame`` overrides the listed components on top of that
frame's coefficients (the others follow the capture), and ``--coeffs`` alone is the whole coefficient vector (the
components it does not list are 0).

A video render stopped by Ctrl+C (SIGINT) or SIGTERM finishes its MP4 (it plays, with the frames rendered so far),
says ``interrupted: x.mp4 holds N frames (S s) of M`` and exits with 128 + the signal: 130 for Ctrl+C, 143 for
SIGTERM (what a shell reports for a process the signal ended).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from puppet.cli.common import add_stage_args, coeff_arg, console, render_error, rig_from, stage_from
from puppet.errors import UsageError

FRAME_HELP = "the capture frame: a picture shows it, a video and the window start there (default 0)"
COEFFS_HELP = (
    "coefficients in sigma, comma-separated (pc1,pc2,...): with --frame, they override the listed components on "
    "top of that frame's coefficients (the others follow the capture); alone, the whole coefficient vector (the "
    "components not listed are 0)"
)
INTERRUPT_HELP = (
    "Ctrl+C or SIGTERM during a video stops it cleanly: the MP4 is finished and plays with the frames rendered "
    "so far, one line says how many, and the exit status is 130 (Ctrl+C) or 143 (SIGTERM)."
)


@dataclass(frozen=True)
class Pose:
    """What ``--frame`` and ``--coeffs`` ask for: the capture frame to show (or start from), and the components
    held at given values over the capture (``held`` True), as :func:`pose_from` works them out."""

    frame: int
    values: np.ndarray  # (k,) float32: the held value of each component where ``held``
    held: np.ndarray  # (k,) bool

    def coefficients(self, scores: np.ndarray) -> np.ndarray:
        """The (k,) float32 coefficients of a still (before the valid-space clamp): the frame's, with the held
        components replaced."""
        return self.apply(np.asarray(scores, dtype=np.float32)[self.frame])

    def apply(self, frames: np.ndarray) -> np.ndarray:
        """``frames`` ((k,) or (N, k)) with the held components replaced, as a copy (float32)."""
        out = np.array(frames, dtype=np.float32)
        out[..., self.held] = self.values[self.held]
        return out


def pose_from(frame: int | None, coeffs: str | None, scores: np.ndarray, k: int) -> Pose:
    """The :class:`Pose` of ``--frame`` (None: not given) and ``--coeffs`` (the comma-separated text, or None)
    for a capture's ``scores`` (N, k): with ``frame``, the listed components override that frame's; ``coeffs``
    alone holds every component (those not listed at 0); neither, frame 0 as captured. A frame outside the
    capture, or coefficients that are not numbers, are a UsageError."""
    n = len(scores)
    if frame is not None and not 0 <= frame < n:
        raise UsageError(f"--frame {frame} is outside the capture (0..{n - 1})")
    values = np.zeros(k, dtype=np.float32)
    held = np.zeros(k, dtype=bool)
    if coeffs:
        values = coeff_arg(coeffs, k)
        listed = min(len(coeffs.split(",")), k)
        held[: listed if frame is not None else k] = True
    return Pose(0 if frame is None else int(frame), values, held)


def hold_pose(state, pose: Pose) -> None:
    """Put a :class:`~puppet.studio.state.StudioState` at ``pose``: playback at its frame, its held components
    on the sliders (the window then shows :meth:`Pose.coefficients`, clamped)."""
    state.playback.seek(pose.frame)
    for i in np.flatnonzero(pose.held):
        state.set_slider(int(i), float(pose.values[i]))


def _playback(track: np.ndarray, rate: float, fps: float, seconds: float | None, start: int = 0) -> np.ndarray:
    """What the window shows while playing ``track`` from frame ``start`` for ``seconds`` (default: the length
    of the capture), frame by frame at ``fps`` (:func:`~puppet.live.playback.playback_frames` from a frame)."""
    from puppet.live.playback import Playback, playback_frames

    if not start:
        return playback_frames(track, rate, fps, seconds)
    total = seconds if seconds is not None else len(track) / rate
    n = max(1, int(round(total * fps)))
    pb = Playback(np.asarray(track, dtype=np.float32), rate, playing=True)
    pb.seek(start)
    out = np.empty((n, track.shape[1]), dtype=np.float32)
    for i in range(n):
        out[i] = pb.current()
        pb.tick(1.0 / fps)
    return out


def cmd_render(args: argparse.Namespace) -> int:
    """Render a PNG of one frame or coefficient vector, or an MP4 of the capture, with no window. A video
    stopped by Ctrl+C or SIGTERM is finished and said in one line; the exit status is 128 + the signal."""
    from puppet.errors import check_output_path
    from puppet.export.video import Interrupted
    from puppet.render.offscreen import IMAGE_FORMATS

    out = check_output_path(args.output, "picture or video")  # said before the model is fitted
    if out.suffix.lower() not in (".mp4", *IMAGE_FORMATS):
        what = f"a {out.suffix} file" if out.suffix else "a file with no extension"
        raise UsageError(f"{out}: render cannot write {what}; write .png or .jpg (one frame) or .mp4 (a video)")
    if args.coeffs:
        coeff_arg(args.coeffs, 1)  # a mistyped --coeffs is said before the model is fitted
    if out.suffix.lower() == ".mp4" and not args.fps > 0:
        raise UsageError(f"--fps must be positive, got {args.fps:g}")
    ses = stage_from(args)
    pose = pose_from(args.frame, args.coeffs, ses.scores, ses.model.k)
    try:
        if args.window:
            return _render_window(args, ses, out, pose)
        if ses.character is not None:
            return _render_character(args, ses, out, pose)
        return _render_faces(args, ses, out, pose)
    except Interrupted as exc:
        console().print(exc.summary(), markup=False, soft_wrap=True)
        return exc.status


def _render_faces(args: argparse.Namespace, ses, out: Path, pose: Pose) -> int:
    """A PNG or an MP4 of the captured face beside the new face (alone with ``--single``)."""
    from puppet.export.video import render_video, video_plan
    from puppet.render.offscreen import OffscreenStudio, RenderError

    model = ses.model
    right = None if args.single else ses.new_face
    con = console()
    try:
        with OffscreenStudio(args.size, left=model, right=right, levels=args.levels) as studio:
            if out.suffix.lower() == ".mp4":
                frames = _playback(ses.scores, ses.rate, args.fps, args.seconds, pose.frame)
                frames = model.clamp(pose.apply(frames))
                con.print(video_plan(out, len(frames), args.fps), markup=False, soft_wrap=True)
                with _live_senders(args, ses, model, pose.frame) as send:
                    render_video(
                        studio, out, frames, fps=args.fps, mode=args.mode, markers=args.markers, on_frame=send
                    )
                con.print(
                    f"{out}: {len(frames)} frames at {args.fps:g} fps ({len(frames) / args.fps:.2f} s)",
                    markup=False,
                    soft_wrap=True,
                )
            else:
                c = model.clamp(pose.coefficients(ses.scores))
                studio.save_png(out, c, mode=args.mode, markers=args.markers)
                con.print(f"{out}: coefficients {', '.join(f'{v:+.2f}' for v in c)}", markup=False, soft_wrap=True)
    except RenderError as exc:
        raise render_error(exc) from None
    return 0


@contextmanager
def _live_senders(args: argparse.Namespace, ses, model, start: int = 0) -> Iterator:
    """``perform --headless --send``: yields ``send(i, coefficients)`` for the rendered frames (None without
    ``--send``), which sends frame i with the capture's head (played from frame ``start``) and paces the video
    to real time, so that the receivers see the performance at its speed."""
    import time

    from puppet.export.send import open_senders

    senders = open_senders(getattr(args, "send", None) or (), model)
    if not senders:
        yield None
        return
    heads = None if ses.head is None else _playback(ses.head, ses.rate, args.fps, args.seconds, start)
    con = console()
    begin = time.monotonic()

    def send(i: int, c) -> None:
        t = i / args.fps
        wait = begin + t - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        senders.send(t, c, None if heads is None else heads[min(i, len(heads) - 1)])
        for err in senders.new_errors():
            con.print(f"warning: {err}", style="yellow", markup=False, soft_wrap=True)

    try:
        yield send
    finally:
        senders.close()
    for line in senders.summary():
        con.print(f"sent: {line}", markup=False, soft_wrap=True)


def _new_face(ses):
    """The new face the window is given: none when a character takes the right side (the fox is not made)."""
    return None if ses.character is not None else ses.new_face


def _render_character(args: argparse.Namespace, ses, out: Path, pose: Pose) -> int:
    """A PNG or an MP4 of the captured face beside the performer's character (``--character``; alone with
    ``--single``): each frame the character's targets take the rig weights and its head the capture's turn."""
    from puppet.render.offscreen import OffscreenStudio, RenderError

    model, ch = ses.model, ses.character
    single = bool(getattr(args, "single", False))
    faces = {"left": ch.face} if single else {"left": model, "right": ch.face}

    def draw(studio, c, head) -> np.ndarray:
        weights, pose_ = ch.weights(c), ch.head_pose(head)
        if single:
            return studio.render(weights, args.mode, args.markers, poses=[pose_])
        return studio.render(c, args.mode, args.markers, right_coeffs=weights, poses=[None, pose_])

    con = console()
    try:
        with OffscreenStudio(args.size, levels=args.levels, separate_cameras=True, **faces) as studio:
            if out.suffix.lower() == ".mp4":
                from puppet.export.video import video_plan, write_video

                frames = _playback(ses.scores, ses.rate, args.fps, args.seconds, pose.frame)
                frames = model.clamp(pose.apply(frames))
                heads = None
                if ses.head is not None:
                    heads = _playback(ses.head, ses.rate, args.fps, args.seconds, pose.frame)
                con.print(video_plan(out, len(frames), args.fps), markup=False, soft_wrap=True)
                with _live_senders(args, ses, model, pose.frame) as send:
                    write_video(
                        out, studio.size, args.fps, len(frames),
                        lambda i: draw(studio, frames[i], None if heads is None else heads[i]),
                        on_frame=None if send is None else (lambda i: send(i, frames[i])),
                    )  # fmt: skip
                con.print(
                    f"{out}: {len(frames)} frames at {args.fps:g} fps ({len(frames) / args.fps:.2f} s), "
                    f"{Path(ch.source).name} playing {ch.k} ARKit shapes",
                    markup=False,
                    soft_wrap=True,
                )
            else:
                from puppet.render.offscreen import save_image

                c = model.clamp(pose.coefficients(ses.scores))
                head = None if ses.head is None else ses.head[min(pose.frame, len(ses.head) - 1)]
                save_image(out, draw(studio, c, head))
                weights = ", ".join(f"{n} {w:.2f}" for n, w in zip(ch.targets, ch.weights(c), strict=True))
                con.print(f"{out}: {Path(ch.source).name}: {weights}", markup=False, soft_wrap=True)
    except RenderError as exc:
        raise render_error(exc) from None
    return 0


def _render_window(args: argparse.Namespace, ses, out: Path, pose: Pose) -> int:
    """The whole studio window (panel, both faces, status line) drawn offscreen to a PNG or an MP4."""
    from puppet.render.offscreen import RenderError, save_image
    from puppet.studio.window import StudioWindow

    try:
        win = StudioWindow(
            ses.model, _new_face(ses), ses.scores, ses.rate, size=args.size, levels=args.levels, offscreen=True,
            clock=lambda: 0.0, head=ses.head, character=ses.character,
        )  # fmt: skip
    except RenderError as exc:
        raise render_error(exc) from None
    con = console()
    try:
        hold_pose(win.state, pose)
        win.show_markers = args.markers
        win.show_help = getattr(args, "help_overlay", False)
        if args.mode == "wire":
            win.draw_mode = 1
        if out.suffix.lower() == ".mp4":
            from puppet.export.video import video_plan, write_video

            n = max(1, int(round((args.seconds or ses.scores.shape[0] / ses.rate) * args.fps)))
            win.state.toggle_play()
            con.print(video_plan(out, n, args.fps), markup=False, soft_wrap=True)
            write_video(out, win.size, args.fps, n, lambda _i: win.snapshot(dt=1.0 / args.fps))
            con.print(
                f"{out}: the studio window, {n} frames at {args.fps:g} fps ({n / args.fps:.2f} s)",
                markup=False,
                soft_wrap=True,
            )
        else:
            save_image(out, win.snapshot())
            con.print(
                f"{out}: the studio window at frame {win.state.playback.frame}", markup=False, soft_wrap=True
            )
    finally:
        win.close()
    return 0


def cmd_perform(args: argparse.Namespace) -> int:
    """Open the studio window (or, with --headless, render the capture's playback to a video)."""
    if args.headless:
        if not args.output:
            raise UsageError("--headless renders to a file: give -o FILE.mp4")
        from puppet.export.send import parse_send_spec

        for spec in args.send or ():
            parse_send_spec(spec)  # said before the model is fitted
        args.single = False
        args.window = False
        if args.seconds is None:
            args.seconds = 10.0
        if args.device:
            return _perform_headless_live(args)
        return cmd_render(args)
    import os

    from puppet.export.send import open_senders, parse_send_spec
    from puppet.studio.window import StudioWindow

    for spec in args.send or ():
        parse_send_spec(spec)  # a mistyped --send is said before the model is fitted
    what = args.capture or args.model or "the embedded performance on the realistic head"
    console().print(f"opening {what}: fitting the face model and building the faces ...", style="dim")
    if args.coeffs:
        coeff_arg(args.coeffs, 1)  # a mistyped --coeffs is said before the model is fitted
    ses = stage_from(args)
    pose = pose_from(args.frame, args.coeffs, ses.scores, ses.model.k)
    _offer_recovery(args.library)

    senders = open_senders(args.send or (), ses.model)  # a bad --send is said before the devices open
    try:
        # the devices and mapping are checked before the display: both get said, and which mapping drives each
        rig = rig_from(args, ses.model, say=True)
    except BaseException:
        senders.close()
        raise
    if (
        not os.environ.get("DISPLAY")
        and not os.environ.get("WAYLAND_DISPLAY")
        and sys.platform.startswith("linux")
    ):
        rig.close()
        senders.close()
        raise UsageError("no display: run with --headless --seconds S -o FILE.mp4, or start an X server (Xvfb)")
    try:
        win = StudioWindow(
            ses.model, _new_face(ses), ses.scores, ses.rate, size=args.size, levels=args.levels,
            face_path=args.face or "new_face.npz", rig=rig, library=args.library,
            senders=senders, head=ses.head, character=ses.character,
        )  # fmt: skip
    except Exception as exc:  # pygame.error and GL context errors carry no common base
        rig.close()
        senders.close()
        raise UsageError(f"cannot open the studio window: {exc}") from None
    try:
        hold_pose(win.state, pose)
        if not args.paused:
            win.state.toggle_play()
        win.run(seconds=args.seconds)
    finally:
        win.close()
    return 0


def _perform_headless_live(args: argparse.Namespace) -> int:
    """``perform --headless --device``: the devices drive the face for ``--seconds`` (a crash-safe take in the
    library, as ``record`` makes it), then that performance is rendered to the video, as ``export`` renders a
    take. The video is the live performance, not the capture's playback."""
    from pathlib import Path

    from puppet.cli.common import refuse_keyboard
    from puppet.cli.takes import cmd_export, cmd_record
    from puppet.errors import check_output_path

    out = check_output_path(args.output, "video")
    if out.suffix.lower() != ".mp4":
        raise UsageError(f"{out}: --headless --device renders a video: give -o FILE.mp4")
    refuse_keyboard(args.device, "perform --headless")
    if args.coeffs or args.frame is not None:
        raise UsageError("--frame and --coeffs pose the playback; with --device the devices drive the face")
    from puppet.takes.library import TakeLibrary

    take = TakeLibrary(args.library).folder / f"{out.stem}.take"
    n = 1
    while take.exists():
        n += 1
        take = take.with_name(f"{out.stem}-{n}.take")
    take.parent.mkdir(parents=True, exist_ok=True)
    face = args.face
    record = argparse.Namespace(
        device=args.device, mapping=args.mapping, seconds=args.seconds, output=str(take), rate=args.rate,
        slate=None, library=args.library, scene="1", shot="1", notes="perform --headless", model=args.model,
        capture=args.capture, format=args.format, send=args.send,
    )  # fmt: skip
    from puppet.cli.takes import _record_model

    record.loaded_model = _record_model(record)  # opened once, for the take and its video
    rc = cmd_record(record)
    if rc != 0 or not Path(take).exists():
        return rc
    export = argparse.Namespace(
        take=str(take), to=str(out), model=args.model, capture=args.capture, format=args.format, face=face,
        fps=args.fps, single=False, levels=args.levels, size=args.size, dialect=None,
        loaded_model=record.loaded_model,
    )  # fmt: skip
    return cmd_export(export)


def _offer_recovery(library: str) -> None:
    """After a crash, say which takes were left unfinished, and recover them when the user agrees."""
    from puppet.takes.library import TakeLibrary

    lib = TakeLibrary(library)
    left = lib.unfinished()
    if not left:
        return
    con = console()
    names = ", ".join(getattr(t, "slate", str(t)) for t in left)
    con.print(f"[yellow]{len(left)} take(s) in {library}/ were not finished (a crash?): {names}[/]")
    answer = "n"
    if sys.stdin is not None and sys.stdin.isatty():
        answer = input("recover them now? [Y/n] ").strip().lower() or "y"
    if answer.startswith("y"):
        for t in left:
            take = lib.recover(getattr(t, "path", t))
            con.print(f"  {take.slate or t}: {take.n_frames} frames recovered")
    else:
        con.print(f"  run `facepuppet recover --library {library}` to bring them back")


def add_commands(sub) -> None:
    """Register this group's subcommands."""
    r = sub.add_parser(
        "render",
        help="render a PNG of one frame, or an MP4 of the capture, with no window",
        description="Render a PNG of one frame or coefficient vector, or an MP4 of the capture's playback, "
        "offscreen. An MP4 says its length first (frames, fps, seconds) and shows a progress bar. "
        + INTERRUPT_HELP,
    )
    r.add_argument("-o", "--output", required=True, metavar="OUT.png|OUT.mp4")
    add_stage_args(r)
    r.add_argument("--frame", type=int, metavar="N", help=FRAME_HELP)
    r.add_argument("--coeffs", metavar="C1,C2,...", help=COEFFS_HELP)
    r.add_argument("--seconds", type=float, help="length of an MP4 (default: the whole capture)")
    r.add_argument("--fps", type=float, default=30.0, help="frame rate of an MP4 (default 30)")
    r.add_argument("--mode", choices=("surface", "wire"), default="surface")
    r.add_argument("--markers", action="store_true", help="overlay the markers and wireframe on the surface")
    r.add_argument("--single", action="store_true", help="only the captured face, not the new face beside it")
    r.add_argument("--window", action="store_true", help="the whole studio window: panel, both faces, status")
    r.add_argument("--help-overlay", action="store_true", help="with --window, show the keys (the H overlay)")
    r.set_defaults(func=cmd_render)

    f = sub.add_parser("perform", help="the studio window: play the capture, vary the components, edit a face")
    add_stage_args(f)
    f.add_argument(
        "--headless", action="store_true",
        help="no window: render to -o FILE.mp4 the playback, or with --device the live performance",
    )  # fmt: skip
    f.add_argument("-o", "--output", metavar="FILE.mp4", help="with --headless, the video to write")
    f.add_argument("--seconds", type=float, help="stop after this long (headless default: 10)")
    f.add_argument("--fps", type=float, default=30.0, help="with --headless, the video's frame rate")
    f.add_argument(
        "--device", action="append", metavar="SPEC", help="a controller (repeatable), e.g. midi://nanoKONTROL2"
    )
    f.add_argument("--mapping", metavar="FILE", help="the mapping file (default: the device's shipped mapping)")
    f.add_argument("--rate", type=float, default=60.0, help="frame rate of the control engine (default 60)")
    f.add_argument("--paused", action="store_true", help="start with the capture paused (Space plays)")
    f.add_argument("--frame", type=int, metavar="N", help=FRAME_HELP)
    f.add_argument("--coeffs", metavar="C1,C2,...", help=COEFFS_HELP)
    f.add_argument(
        "--send", action="append", metavar="SPEC",
        help="send each frame live (repeatable): vmc://HOST:PORT (VMC blendshapes and head, e.g. VSeeFace on "
        "vmc://127.0.0.1:39539), osc://HOST:PORT, midi://virtual:NAME; headless, the video plays in real time",
    )  # fmt: skip
    f.add_argument("--library", default="takes", help="take library folder for recordings (default takes/)")
    f.add_argument("--mode", choices=("surface", "wire"), default="surface", help=argparse.SUPPRESS)
    f.add_argument("--markers", action="store_true", help=argparse.SUPPRESS)
    f.set_defaults(func=cmd_perform)
