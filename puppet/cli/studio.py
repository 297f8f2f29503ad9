"""The studio and its pictures: perform (the window, or a video headless) and render."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from puppet.cli.common import add_stage_args, coeff_arg, console, render_error, rig_from, stage_from
from puppet.errors import UsageError


def cmd_render(args: argparse.Namespace) -> int:
    """Render a PNG of one frame or coefficient vector, or an MP4 of the whole capture, with no window."""
    from puppet.export.video import render_video
    from puppet.live.playback import playback_frames
    from puppet.render.offscreen import IMAGE_FORMATS, OffscreenStudio, RenderError

    out = Path(args.output)
    if out.suffix.lower() not in (".mp4", *IMAGE_FORMATS):
        what = f"a {out.suffix} file" if out.suffix else "a file with no extension"
        raise UsageError(f"{out}: render cannot write {what}; write .png or .jpg (one frame) or .mp4 (a video)")
    ses = stage_from(args)
    if args.window:
        return _render_window(args, ses, out)
    if ses.character is not None:
        return _render_character(args, ses, out)
    model = ses.model
    right = None if args.single else ses.new_face
    try:
        with OffscreenStudio(args.size, left=model, right=right, levels=args.levels) as studio:
            if out.suffix.lower() == ".mp4":
                frames = playback_frames(ses.scores, ses.rate, args.fps, args.seconds)
                frames = model.clamp(frames)
                with _live_senders(args, ses, model) as send:
                    render_video(
                        studio, out, frames, fps=args.fps, mode=args.mode, markers=args.markers, on_frame=send
                    )
                console().print(
                    f"{out}: {len(frames)} frames at {args.fps:g} fps ({len(frames) / args.fps:.2f} s)"
                )
            else:
                if args.coeffs:
                    c = coeff_arg(args.coeffs, model.k)
                else:
                    if not 0 <= args.frame < len(ses.scores):
                        raise UsageError(f"--frame {args.frame} is outside the capture (0..{len(ses.scores) - 1})")
                    c = ses.scores[args.frame]
                c = model.clamp(c)
                studio.save_png(out, c, mode=args.mode, markers=args.markers)
                console().print(f"{out}: coefficients {', '.join(f'{v:+.2f}' for v in c)}")
    except RenderError as exc:
        raise render_error(exc) from None
    return 0


@contextmanager
def _live_senders(args: argparse.Namespace, ses, model) -> Iterator:
    """``perform --headless --send``: yields ``send(i, coefficients)`` for the rendered frames (None without
    ``--send``), which sends frame i with the capture's head and paces the video to real time, so that the
    receivers see the performance at its speed."""
    import time

    from puppet.export.send import open_senders
    from puppet.live.playback import playback_frames

    senders = open_senders(getattr(args, "send", None) or (), model)
    if not senders:
        yield None
        return
    heads = None if ses.head is None else playback_frames(ses.head, ses.rate, args.fps, args.seconds)
    con = console()
    start = time.monotonic()

    def send(i: int, c) -> None:
        t = i / args.fps
        wait = start + t - time.monotonic()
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


def _render_character(args: argparse.Namespace, ses, out: Path) -> int:
    """A PNG or an MP4 of the captured face beside the performer's character (``--character``; alone with
    ``--single``): each frame the character's targets take the rig weights and its head the capture's turn."""
    import numpy as np

    from puppet.live.playback import playback_frames
    from puppet.render.offscreen import OffscreenStudio, RenderError

    model, ch = ses.model, ses.character
    single = bool(getattr(args, "single", False))
    faces = {"left": ch.face} if single else {"left": model, "right": ch.face}

    def draw(studio, c, head) -> np.ndarray:
        weights, pose = ch.weights(c), ch.head_pose(head)
        if single:
            return studio.render(weights, args.mode, args.markers, poses=[pose])
        return studio.render(c, args.mode, args.markers, right_coeffs=weights, poses=[None, pose])

    try:
        with OffscreenStudio(args.size, levels=args.levels, separate_cameras=True, **faces) as studio:
            if out.suffix.lower() == ".mp4":
                from puppet.export.video import VideoWriter
                from puppet.progress import progress

                frames = model.clamp(playback_frames(ses.scores, ses.rate, args.fps, args.seconds))
                heads = None if ses.head is None else playback_frames(ses.head, ses.rate, args.fps, args.seconds)
                with (
                    _live_senders(args, ses, model) as send,
                    VideoWriter(out, studio.size, args.fps) as writer,
                    progress(len(frames), out.name, verb="rendering", unit="frames") as bar,
                ):
                    for i, c in enumerate(frames):
                        writer.write(draw(studio, c, None if heads is None else heads[i]))
                        if send is not None:
                            send(i, c)
                        bar.advance()
                console().print(
                    f"{out}: {len(frames)} frames at {args.fps:g} fps ({len(frames) / args.fps:.2f} s), "
                    f"{Path(ch.source).name} playing {ch.k} ARKit shapes"
                )
            else:
                from puppet.render.offscreen import save_image

                if args.coeffs:
                    c = coeff_arg(args.coeffs, model.k)
                elif not 0 <= args.frame < len(ses.scores):
                    raise UsageError(f"--frame {args.frame} is outside the capture (0..{len(ses.scores) - 1})")
                else:
                    c = ses.scores[args.frame]
                c = model.clamp(c)
                head = None if ses.head is None else ses.head[min(max(args.frame, 0), len(ses.head) - 1)]
                save_image(out, draw(studio, c, head))
                weights = ", ".join(f"{n} {w:.2f}" for n, w in zip(ch.targets, ch.weights(c), strict=True))
                console().print(f"{out}: {Path(ch.source).name}: {weights}", soft_wrap=True)
    except RenderError as exc:
        raise render_error(exc) from None
    return 0


def _render_window(args: argparse.Namespace, ses, out: Path) -> int:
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
    try:
        win.state.playback.seek(args.frame)
        if args.coeffs:
            for i, v in enumerate(coeff_arg(args.coeffs, ses.model.k)):
                if v:
                    win.state.set_slider(i, float(v))
        win.show_markers = args.markers
        if args.mode == "wire":
            win.draw_mode = 1
        if out.suffix.lower() == ".mp4":
            from puppet.export.video import VideoWriter
            from puppet.progress import progress

            n = int(round((args.seconds or ses.scores.shape[0] / ses.rate) * args.fps))
            win.state.toggle_play()
            with (
                VideoWriter(out, win.size, args.fps) as writer,
                progress(n, out.name, verb="rendering", unit="frames") as bar,
            ):
                for _ in range(n):
                    writer.write(win.snapshot(dt=1.0 / args.fps))
                    bar.advance()
            console().print(f"{out}: the studio window, {n} frames at {args.fps:g} fps")
        else:
            save_image(out, win.snapshot())
            console().print(f"{out}: the studio window at frame {win.state.playback.frame}")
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
        args.frame = 0
        args.coeffs = None
        if args.seconds is None:
            args.seconds = 10.0
        return cmd_render(args)
    import os

    from puppet.export.send import open_senders, parse_send_spec
    from puppet.studio.window import StudioWindow

    for spec in args.send or ():
        parse_send_spec(spec)  # a mistyped --send is said before the model is fitted
    what = args.capture or args.model or "the embedded performance on the realistic head"
    console().print(f"opening {what}: fitting the face model and building the faces ...", style="dim")
    ses = stage_from(args)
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
        if not args.paused:
            win.state.toggle_play()
        win.run(seconds=args.seconds)
    finally:
        win.close()
    return 0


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
    r = sub.add_parser("render", help="render a PNG of one frame, or an MP4 of the capture, with no window")
    r.add_argument("-o", "--output", required=True, metavar="OUT.png|OUT.mp4")
    add_stage_args(r)
    r.add_argument("--frame", type=int, default=0, help="capture frame for a PNG (default 0)")
    r.add_argument("--coeffs", help="coefficients in sigma for a PNG, comma-separated (pc1,pc2,...)")
    r.add_argument("--seconds", type=float, help="length of an MP4 (default: the whole capture)")
    r.add_argument("--fps", type=float, default=30.0, help="frame rate of an MP4 (default 30)")
    r.add_argument("--mode", choices=("surface", "wire"), default="surface")
    r.add_argument("--markers", action="store_true", help="overlay the markers and wireframe on the surface")
    r.add_argument("--single", action="store_true", help="only the captured face, not the new face beside it")
    r.add_argument("--window", action="store_true", help="the whole studio window: panel, both faces, status")
    r.set_defaults(func=cmd_render)

    f = sub.add_parser("perform", help="the studio window: play the capture, vary the components, edit a face")
    add_stage_args(f)
    f.add_argument("--headless", action="store_true", help="no window: render the playback to -o FILE.mp4")
    f.add_argument("-o", "--output", metavar="FILE.mp4", help="with --headless, the video to write")
    f.add_argument("--seconds", type=float, help="stop after this long (headless default: 10)")
    f.add_argument("--fps", type=float, default=30.0, help="with --headless, the video's frame rate")
    f.add_argument(
        "--device", action="append", metavar="SPEC", help="a controller (repeatable), e.g. midi://nanoKONTROL2"
    )
    f.add_argument("--mapping", metavar="FILE", help="the mapping file (default: the device's shipped mapping)")
    f.add_argument("--rate", type=float, default=60.0, help="frame rate of the control engine (default 60)")
    f.add_argument("--paused", action="store_true", help="start with the capture paused (Space plays)")
    f.add_argument(
        "--send", action="append", metavar="SPEC",
        help="send each frame live (repeatable): vmc://HOST:PORT (VMC blendshapes and head, e.g. VSeeFace on "
        "vmc://127.0.0.1:39539), osc://HOST:PORT, midi://virtual:NAME; headless, the video plays in real time",
    )  # fmt: skip
    f.add_argument("--library", default="takes", help="take library folder for recordings (default takes/)")
    f.add_argument("--mode", choices=("surface", "wire"), default="surface", help=argparse.SUPPRESS)
    f.add_argument("--markers", action="store_true", help=argparse.SUPPRESS)
    f.set_defaults(func=cmd_perform)
