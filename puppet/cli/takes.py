"""Commands on takes: record (headless), recover, edit, export."""

from __future__ import annotations

import argparse
from pathlib import Path

from puppet.cli.common import console, refuse_keyboard, rig_from, size_arg, stage_from
from puppet.errors import FacepuppetError, UsageError


def _record_model(args: argparse.Namespace):
    """The face model a recording is made with: --model, else the one fitted from --capture (or the default)."""
    from puppet.face.model import FaceModel

    loaded = getattr(args, "loaded_model", None)  # a caller that has it already (perform --headless --device)
    if loaded is not None:
        return loaded
    if args.model:
        return FaceModel.load(args.model, orthonormal=True)
    args.face = None
    return stage_from(args).model


def cmd_record(args: argparse.Namespace) -> int:
    """Record a take headless: run the devices' engine at the rate for S seconds, journaling every frame."""
    import signal
    import threading

    from puppet.export.send import open_senders, parse_send_spec
    from puppet.progress import progress
    from puppet.takes.library import TakeLibrary, take_metadata
    from puppet.takes.recorder import record, start_take

    if not args.device:
        raise UsageError("record needs --device SPEC (repeatable), e.g. --device sim://sim_demo")
    refuse_keyboard(args.device, "record")  # said before the model is fitted
    if not args.seconds >= 0:
        raise UsageError(
            f"--seconds must be 0 (open and check everything, record nothing) or more, got {args.seconds:g}"
        )
    for spec in args.send or ():
        parse_send_spec(spec)  # a mistyped --send is said before the model is fitted
    from puppet.errors import check_output_path

    if args.output:
        check_output_path(args.output, "take")  # said before the model is fitted or a device opens
    library = TakeLibrary(args.library)
    model = _record_model(args)
    senders = open_senders(args.send or (), model)  # a bad --send is said before any device opens
    try:
        rig = rig_from(args, model, window=False, command="record")
    except BaseException:
        senders.close()
        raise
    con = console()
    if args.seconds == 0:  # a dry run: the model, the mapping, the devices and the senders are ready
        names = ", ".join(d.name for d in rig.devices)
        rig.close()
        senders.close()
        mapping = Path(rig.mapping.source).name if rig.mapping.source else "its mapping"
        con.print(
            f"ready: {names} on {mapping}; --seconds 0 records nothing, no take written",
            markup=False,
            soft_wrap=True,
        )
        return 0
    writer = None
    old_term = None
    if threading.current_thread() is threading.main_thread():

        def _stop(_signum, _frame):
            raise KeyboardInterrupt

        old_term = signal.signal(signal.SIGTERM, _stop)  # a polite kill finishes the take like Ctrl+C
    try:
        meta = take_metadata(
            model,
            rig.mapping,
            rig.specs,
            args.rate,
            args.slate or "",
            args.notes or "",
            [d.name for d in rig.devices],
        )
        writer = start_take(library, meta, model.k, args.output, args.scene, args.shot, args.slate)
        path, slate = writer.path, writer.metadata["slate"]
        expected = int(args.seconds * args.rate + 1e-6)
        con.print(
            f"recording {slate} to {path}: {args.seconds:g} s at {args.rate:g} Hz (Ctrl+C stops early)",
            markup=False,
            soft_wrap=True,
        )
        with progress(expected, slate, unit="frames", console=con, complete=False) as bar:
            every = max(1, int(args.rate // 10))

            def on_frame(n: int, _t: float) -> None:
                if n % every == 0:
                    bar.update(n)
                    for line in rig.device_news():
                        con.print(f"warning: {line}", style="yellow", markup=False, soft_wrap=True)

            def on_coeffs(t: float, c) -> None:
                senders.send(t, c)
                for err in senders.new_errors():
                    con.print(f"warning: {err}", style="yellow", markup=False, soft_wrap=True)

            result = record(
                rig.engine, rig.events.drain, writer, args.seconds, on_frame=on_frame,
                on_coeffs=on_coeffs if senders else None,
            )  # fmt: skip
            bar.update(result.frames)
        writer.close(result.summary())
    finally:
        if writer is not None and not writer.closed:
            writer.close({"aborted": "the recorder stopped on an error"})
        rig.close()
        senders.close()
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    lat = result.latency
    con.print(
        f"{slate}: {result.frames} frames of {result.expected} ({result.dropped} dropped, "
        f"{result.late_frames} late), {result.journal.events} events, {result.elapsed:.2f} s"
        + (" (stopped early)" if result.interrupted else ""),
        markup=False,
        soft_wrap=True,
    )
    if "median_ms" in lat:
        con.print(
            f"latency: median {lat['median_ms']:.2f} ms, p99 {lat['p99_ms']:.2f} ms, max {lat['max_ms']:.2f} ms"
        )
    con.print(
        f"journal: {result.journal.bytes / 1e6:.2f} MB in {result.journal.flushes} flushes, "
        f"worst flush interval {result.journal.max_flush_gap_s * 1000:.1f} ms"
    )
    bad = rig.engine.stats.nonfinite
    if bad or rig.engine.stats.nonfinite_coefficients:
        what = ", ".join(f"{dev} {n}" for dev, n in sorted(bad.items())) or "none from devices"
        con.print(
            f"warning: non-finite values (NaN, inf) dropped: {what}; "
            f"{rig.engine.stats.nonfinite_coefficients} coefficients replaced by the base (no frame lost)",
            style="yellow", markup=False, soft_wrap=True,
        )  # fmt: skip
    for err in senders.new_errors():
        con.print(f"warning: {err}", style="yellow", markup=False, soft_wrap=True)
    for line in senders.summary():
        con.print(f"sent: {line}", markup=False, soft_wrap=True)
    con.print(f"take written to {path}", markup=False, soft_wrap=True)
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    """Finish crashed takes: the one named, or every unfinished take in the library; say what came back."""
    from puppet.takes.journal import JournalError, recover_journal
    from puppet.takes.library import TakeLibrary

    con = console()
    if args.take:
        paths = [Path(args.take)]
        if not paths[0].exists():
            raise UsageError(f"{args.take}: no such take")
    else:
        library = TakeLibrary(args.library)
        paths = library.unfinished()
        if not paths:
            con.print(f"no unfinished takes in {library.folder}", markup=False, soft_wrap=True)
            return 0
        con.print(f"{len(paths)} unfinished take(s) in {library.folder}", markup=False, soft_wrap=True)
    failed = []
    for p in paths:
        try:
            _, report = recover_journal(p)
        except JournalError as exc:
            if args.take:
                raise
            if "nothing to recover" in str(exc) or "not a facepuppet take" in str(exc):
                # an empty file left by a full disk, or a foreign one: said, and the others still recovered
                con.print(f"skipped {exc}", style="yellow", markup=False, soft_wrap=True)
                continue
            failed.append(str(exc))
            con.print(str(exc), style="red", markup=False, soft_wrap=True)
            continue
        con.print(str(report), markup=False, soft_wrap=True)
    if failed:
        raise UsageError(f"{len(failed)} take(s) could not be recovered: {failed[0]}")
    return 0


def _span(text: str) -> tuple[float | None, float | None]:
    try:
        a, b = text.split(":")
        return (float(a) if a.strip() else None, float(b) if b.strip() else None)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--trim takes START:END in seconds (either may be empty), got {text!r}"
        ) from None


def _blend_arg(text: str) -> tuple[str, float | None]:
    """``OTHER`` or ``OTHER:W``: the other take and its weight (a colon in a path with no number is the path)."""
    head, sep, tail = text.rpartition(":")
    if sep:
        try:
            return head, float(tail)
        except ValueError:
            pass
    return text, None


def cmd_edit(args: argparse.Namespace) -> int:
    """Apply one edit to a take (trim, retime, resample, smooth, blend) and write the result as a new take."""
    from puppet.errors import check_output_path
    from puppet.takes import edits
    from puppet.takes.journal import load_take, write_take

    check_output_path(args.output, "take")
    take = load_take(args.take)
    other = None
    if args.blend is not None:
        other_path, weight = _blend_arg(args.blend)
        other = load_take(other_path)
    method = "cubic" if args.cubic else "linear"
    try:
        if args.trim is not None:
            out = edits.trim(take, *args.trim)
        elif args.retime is not None:
            text = args.retime.strip().lower()
            try:
                number = float(text[:-1] if text.endswith("s") else text)
            except ValueError:
                raise UsageError(
                    f"--retime takes a factor (1.5) or a duration (12s), not {args.retime!r}"
                ) from None
            if text.endswith("s"):
                out = edits.retime(take, new_duration=number, method=method)
            else:
                out = edits.retime(take, factor=number, method=method)
        elif args.resample is not None:
            out = edits.resample(take, args.resample, method)
        elif args.smooth is not None:
            out = edits.smooth(take, args.smooth)
        else:
            out = edits.blend(take, other, weight=weight, crossfade=args.crossfade, method=method)
    except ValueError as exc:
        raise UsageError(f"{args.take}: {exc}") from None
    write_take(out, args.output)
    op = out.metadata["edits"][-1]["op"]
    console().print(
        f"{args.output}: {op} of {args.take}: {out.n_frames} frames at {out.rate:g} Hz, {out.duration:.3f} s",
        markup=False,
        soft_wrap=True,
    )
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """``facepuppet export``: load the take and the model, check they belong together, write the file.

    A video says its length first (frames, fps, seconds) and reports the frames it rendered (at ``--fps``, not
    the take's count). Ctrl+C or SIGTERM stops it cleanly: the MP4 plays with the frames so far, one line says
    how many, and the exit status is 130 (SIGINT) or 143 (SIGTERM); another format stopped part way is removed
    (it would be a torn file) and said the same way."""
    from contextlib import nullcontext

    from puppet.errors import check_output_path
    from puppet.export import EXPORT_FORMATS, dialect_of, export_take
    from puppet.export.sampling import check_model, frames_at
    from puppet.export.video import Interrupted, StopSignals, video_plan
    from puppet.face.model import FaceModel
    from puppet.live.stage import open_stage
    from puppet.takes.journal import load_take

    out = check_output_path(args.to, "export")
    if out.suffix.lower() not in EXPORT_FORMATS:
        what = repr(out.suffix) if out.suffix else "(no extension)"
        raise UsageError(f"{out}: unknown export format {what}; known: {', '.join(EXPORT_FORMATS)}")
    try:
        dialect = dialect_of(out, args.dialect)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.fps is not None and not args.fps > 0:
        raise UsageError(f"--fps must be positive, got {args.fps:g}")
    if not Path(args.take).exists():
        raise UsageError(f"{args.take}: no such take")
    take = load_take(args.take)
    # the model it was recorded with
    model = getattr(args, "loaded_model", None)  # the model the caller recorded with, already open
    if model is not None:
        pass
    elif args.model:
        model = FaceModel.load(args.model, orthonormal=True)
    else:
        model = open_stage(getattr(args, "capture", None), capture_format=getattr(args, "format", None)).model
    right = None
    if args.face:
        from puppet.resources import resolve

        right = FaceModel.load(resolve("face", args.face), what="face")
    con = console()
    video = out.suffix.lower() == ".mp4"
    before = out.stat().st_mtime_ns if out.exists() else None
    try:
        check_model(take, model)
        if video:
            if take.n_frames == 0:
                raise ValueError("the take has no frames")
            _, coeffs, rate = frames_at(take, args.fps)
            n = len(coeffs)
            con.print(video_plan(out, n, rate), markup=False, soft_wrap=True)
        # a video checks for Ctrl+C between its frames (write_video); the other formats stop where they are
        with nullcontext() if video else StopSignals(immediate=True):
            path = export_take(
                take,
                out,
                model,
                right=right,
                fps=args.fps,
                levels=args.levels,
                single=args.single,
                size=args.size,
                dialect=dialect,
            )
    except Interrupted as exc:
        if exc.path is None:  # not a video: what was written of the file is no use
            torn = out.exists() and out.stat().st_mtime_ns != before
            if torn:
                out.unlink(missing_ok=True)
            said = f"interrupted: {out} not written" + (" (the partial file was removed)" if torn else "")
            con.print(said, markup=False, soft_wrap=True)
        else:
            con.print(exc.summary(), markup=False, soft_wrap=True)
        return exc.status
    except FacepuppetError:
        raise
    except ValueError as exc:
        raise UsageError(f"{args.take}: {exc}") from None
    if video:
        what = f"{n} frames at {rate:g} fps, {n / rate:.2f} s"
        if n != take.n_frames:
            what += f" (the take's {take.n_frames} frames at {take.rate:g} Hz, sampled)"
    else:
        what = f"{take.n_frames} frames, {take.duration:.2f} s"
    con.print(
        f"{path}: {what}, {take.k} components ({take.slate or 'take'})",
        markup=False,
        soft_wrap=True,
    )
    return 0


def add_commands(sub) -> None:
    """Register this group's subcommands."""
    rc = sub.add_parser("record", help="record a take headless from devices, crash-safe")
    rc.add_argument(
        "--device", action="append", metavar="SPEC", help="a controller (repeatable), e.g. sim://script.toml"
    )
    rc.add_argument("--mapping", metavar="FILE", help="the mapping file (default: the device's shipped mapping)")
    rc.add_argument(
        "--seconds",
        type=float,
        required=True,
        help="how long to record (0: open and check everything, record nothing)",
    )
    rc.add_argument("-o", "--output", metavar="TAKE", help="the take file (default: the next slate in --library)")
    rc.add_argument("--rate", type=float, default=60.0, help="frame rate of the engine, 1..240 (default 60)")
    rc.add_argument("--slate", help="the take's slate name (default: -o's name, or the library's next)")
    rc.add_argument("--library", default="takes", metavar="DIR", help="the take library folder (default ./takes)")
    rc.add_argument("--scene", default="1", help="scene of the next slate in the library (default 1)")
    rc.add_argument("--shot", default="1", help="shot of the next slate in the library (default 1)")
    rc.add_argument("--notes", help="free text kept with the take")
    rc.add_argument("--model", metavar="MODEL.npz", help="face model (default: fitted from the capture)")
    rc.add_argument("--capture", metavar="FILE", help="capture to fit the model from (default: the embedded one)")
    rc.add_argument("--format", help="capture format when the extension does not say")
    rc.add_argument(
        "--send", action="append", metavar="SPEC",
        help="send each frame live (repeatable): vmc://HOST:PORT (VMC blendshapes, e.g. to VSeeFace), "
        "osc://HOST:PORT, midi://virtual:NAME",
    )  # fmt: skip
    rc.set_defaults(func=cmd_record)

    rv = sub.add_parser("recover", help="finish crashed takes, keeping every frame that reached the disk")
    rv.add_argument("take", nargs="?", help="a take file (default: every unfinished take in --library)")
    rv.add_argument("--library", default="takes", metavar="DIR", help="the take library folder (default ./takes)")
    rv.set_defaults(func=cmd_recover)

    ed = sub.add_parser("edit", help="trim, retime, resample, smooth or blend a take into a new take")
    ed.add_argument("take", help="the take to edit")
    ed.add_argument("-o", "--output", required=True, metavar="OUT", help="the edited take to write")
    one = ed.add_mutually_exclusive_group(required=True)
    one.add_argument("--trim", type=_span, metavar="A:B", help="keep seconds A to B (either may be left out)")
    one.add_argument("--retime", metavar="F|Ns", help="stretch time by F (2: half speed), or to N seconds")
    one.add_argument("--resample", type=float, metavar="HZ", help="resample to HZ frames a second")
    one.add_argument("--smooth", type=float, metavar="HZ", help="zero-phase low-pass at HZ")
    one.add_argument("--blend", metavar="OTHER[:W]", help="mix another take in with weight W (default 0.5)")
    ed.add_argument("--cubic", action="store_true", help="cubic splines for --resample, --retime, --blend")
    ed.add_argument("--crossfade", type=float, metavar="S", help="with --blend: ease into OTHER over S seconds")
    ed.set_defaults(func=cmd_edit)

    from puppet.export import EXPORT_FORMATS

    ex = sub.add_parser(
        "export",
        help="export a recorded take: coefficients (.csv), markers (.trc, .c3d), glTF (.glb) or video (.mp4)",
        description="Export a recorded take in the format the output's extension names: "
        + "; ".join(f"{ext} {what}" for ext, what in EXPORT_FORMATS.items())
        + ".",
    )
    ex.add_argument("take", metavar="TAKE", help="the recorded take to export")
    ex.add_argument("--to", required=True, metavar="FILE", help="output file: .csv, .trc, .c3d, .glb or .mp4")
    ex.add_argument("--model", metavar="MODEL.npz", help="face model (default: fitted from --capture)")
    ex.add_argument(
        "--capture", metavar="FILE", help="the capture the take's model was fitted from (default: the embedded)"
    )
    ex.add_argument("--format", help="capture format when the extension does not say")
    ex.add_argument(
        "--face", metavar="FACE.npz",
        help="the new face beside it in a video (default: the fox); for .glb, a retargeted mesh face to export",
    )  # fmt: skip
    ex.add_argument("--fps", type=float, help="frame rate of a video (default: the take's rate)")
    ex.add_argument("--single", action="store_true", help="a video of the captured face alone")
    ex.add_argument("--levels", type=int, default=2, help="surface subdivision for .glb and .mp4 (default 2)")
    ex.add_argument("--size", type=size_arg, default=(1280, 720), help="video pixels, WIDTHxHEIGHT (1280x720)")
    from puppet.export import EXPORT_DIALECTS

    ex.add_argument(
        "--as",
        dest="dialect",
        metavar="DIALECT",
        help="the layout, where an extension has several: "
        + "; ".join(f"{ext} {', '.join(d)} (default {next(iter(d))})" for ext, d in EXPORT_DIALECTS.items())
        + ". livelinkface: the Live Link Face CSV (52 ARKit weights) that Unreal and MotionBuilder import",
    )
    ex.set_defaults(func=cmd_export)
