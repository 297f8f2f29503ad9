"""The ``facepuppet`` command line: one subcommand a job, errors in one line and a non-zero exit."""

from __future__ import annotations

import argparse
import csv
import sys
from collections.abc import Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from puppet.capture.capture import CaptureError
from puppet.face.model import ModelError


class CLIError(Exception):
    """A user-facing failure: printed as one line, exit status 2."""


def _console():
    from rich.console import Console

    return Console(highlight=False)


@contextmanager
def _stages(enabled: bool, total: int):
    """A progress bar over the named stages of a long job (hidden for small inputs and non-terminals)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    if not enabled:

        def step(_label: str) -> None:
            return None

        yield step
        return
    with Progress(
        TextColumn("{task.description:<12}"), BarColumn(), TimeElapsedColumn(), transient=True, console=_console()
    ) as progress:
        task = progress.add_task("starting", total=total)
        first = [True]

        def step(label: str) -> None:
            if not first[0]:
                progress.advance(task)
            first[0] = False
            progress.update(task, description=label)

        yield step
        progress.update(task, completed=total)


def _default_capture() -> Path:
    from puppet.resources import default_capture_path

    return default_capture_path()


def cmd_analyze(args: argparse.Namespace) -> int:
    """Fit the PCA face of a capture and report what each component does."""
    from rich.table import Table

    from puppet.capture.formats import read_capture
    from puppet.face.fit import build_model, describe, scores

    path = Path(args.file) if args.file else _default_capture()
    size = path.stat().st_size if path.is_file() else 0
    con = _console()
    with _stages(args.progress or size > 2_000_000, 4) as step:
        step("reading")
        cap = read_capture(path, args.format)
        step("cleaning")
        rigid = args.rigid.split(",") if args.rigid else None
        try:
            model, result = build_model(
                cap,
                k=args.k,
                variance=args.variance,
                do_clean=not args.no_fill,
                stabilise_head=not args.no_stabilise,
                rigid=rigid,
            )
        except ValueError as exc:
            raise CLIError(f"{path}: {exc}") from None
        step("describing")
        readings = describe(model, min(args.show, model.k))
        sc = scores(model, result.capture)
    con.print(
        f"[bold]{path.name}[/]: {cap.n_frames} frames, {cap.n_markers} markers, {cap.rate:g} fps, {cap.units}"
    )
    con.print(f"filled: {result.fill.summary()}")
    for name, (ngaps, nframes) in sorted(result.fill.by_marker().items()):
        methods = sorted({g.method for g in result.fill.gaps if g.marker == name})
        con.print(f"  {name}: {ngaps} gap(s), {nframes} frame(s), {'/'.join(methods)}")
    if result.stabilised_on:
        con.print(f"head stabilised on: {', '.join(result.stabilised_on)}")
    else:
        con.print("head not stabilised")
    table = Table(title=f"{model.k} components explain {model.explained_variance_ratio.sum() * 100:.2f}%")
    for col in ("PC", "variance %", "cumulative %", f"sigma ({cap.units})"):
        table.add_column(col, justify="right")
    cum = np.cumsum(model.explained_variance_ratio)
    for i in range(model.k):
        table.add_row(
            str(i + 1),
            f"{model.explained_variance_ratio[i] * 100:.2f}",
            f"{cum[i] * 100:.2f}",
            f"{model.stddev[i]:.3f}",
        )
    con.print(table)
    for r in readings:
        tops = ", ".join(f"{n} {d:.1f} {direction}" for n, d, direction in r.top_markers)
        con.print(f"[bold]PC{r.index}[/] ({r.variance_ratio * 100:.1f}%): {r.reading}")
        con.print(f"    moves most ({cap.units} per sigma): {tops}")
    if args.output:
        model.save(args.output)
        con.print(f"model written to {args.output}")
    if args.plot:
        from puppet.face.plot import plot_model

        plot_model(model, args.plot, n_components=min(4, model.k))
        con.print(f"plot written to {args.plot}")
    if args.scores:
        times = result.capture.times
        with open(args.scores, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["frame", "time"] + [f"pc{i + 1}" for i in range(model.k)])
            for f in range(len(sc)):
                w.writerow([f, f"{times[f]:.6f}"] + [f"{v:.6f}" for v in sc[f]])
        con.print(f"scores written to {args.scores}")
    return 0


def cmd_convert(args: argparse.Namespace) -> int:
    """Convert a capture between formats."""
    from puppet.capture.formats import read_capture, write_capture

    cap = read_capture(args.input, args.from_format)
    write_capture(cap, args.output, args.to_format)
    _console().print(f"{args.input} -> {args.output}: {cap.n_frames} frames, {cap.n_markers} markers")
    return 0


def cmd_synth(args: argparse.Namespace) -> int:
    """Write a synthetic capture from the articulated face rig (the embedded default comes from here)."""
    from puppet.capture.formats import write_capture
    from puppet.capture.synth import synthesize

    cap, _ = synthesize(n_frames=args.frames, rate=args.rate, seed=args.seed)
    write_capture(cap, args.output, args.format)
    _console().print(f"{args.output}: {cap.n_frames} synthetic frames at {cap.rate:g} fps (seed {args.seed})")
    return 0


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 1280x720, got {text!r}") from None
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"size {text!r} is too small")
    return w, h


def _session(args: argparse.Namespace):
    from puppet.live.stage import load_session

    try:
        return load_session(args.capture, args.model, args.face, args.format)
    except ValueError as exc:
        if isinstance(exc, CaptureError | ModelError):
            raise
        raise CLIError(str(exc)) from None


def _render_error(exc: Exception) -> CLIError:
    return CLIError(f"cannot render: {exc}")


def cmd_render(args: argparse.Namespace) -> int:
    """Render a PNG of one frame or coefficient vector, or an MP4 of the whole capture, with no window."""
    from puppet.live.stage import playback_frames
    from puppet.render.offscreen import OffscreenStudio, RenderError

    out = Path(args.output)
    ses = _session(args)
    if args.window:
        return _render_window(args, ses, out)
    model = ses.model
    right = None if args.single else ses.new_face
    try:
        with OffscreenStudio(args.size, left=model, right=right, levels=args.levels) as studio:
            if out.suffix.lower() == ".mp4":
                frames = playback_frames(ses.scores, ses.rate, args.fps, args.seconds)
                frames = model.clamp(frames)
                studio.render_video(out, frames, fps=args.fps, mode=args.mode, markers=args.markers)
                _console().print(
                    f"{out}: {len(frames)} frames at {args.fps:g} fps ({len(frames) / args.fps:.2f} s)"
                )
            else:
                if args.coeffs:
                    c = _coeff_arg(args.coeffs, model.k)
                else:
                    if not 0 <= args.frame < len(ses.scores):
                        raise CLIError(f"--frame {args.frame} is outside the capture (0..{len(ses.scores) - 1})")
                    c = ses.scores[args.frame]
                c = model.clamp(c)
                studio.save_png(out, c, mode=args.mode, markers=args.markers)
                _console().print(f"{out}: coefficients {', '.join(f'{v:+.2f}' for v in c)}")
    except RenderError as exc:
        raise _render_error(exc) from None
    return 0


def _coeff_arg(text: str, k: int) -> np.ndarray:
    try:
        c = np.array([float(v) for v in text.split(",")], dtype=np.float32)
    except ValueError:
        raise CLIError(f"--coeffs must be comma-separated numbers, got {text!r}") from None
    full = np.zeros(k, dtype=np.float32)
    full[: min(len(c), k)] = c[:k]
    return full


def _render_window(args: argparse.Namespace, ses, out: Path) -> int:
    """The whole studio window (panel, both faces, status line) drawn offscreen to a PNG or an MP4."""
    from PIL import Image

    from puppet.render.offscreen import RenderError
    from puppet.studio.window import StudioWindow

    try:
        win = StudioWindow(
            ses.model, ses.new_face, ses.scores, ses.rate, size=args.size, levels=args.levels, offscreen=True,
            clock=lambda: 0.0,
        )  # fmt: skip
    except RenderError as exc:
        raise _render_error(exc) from None
    try:
        win.state.playback.seek(args.frame)
        if args.coeffs:
            for i, v in enumerate(_coeff_arg(args.coeffs, ses.model.k)):
                if v:
                    win.state.set_slider(i, float(v))
        win.show_markers = args.markers
        if args.mode == "wire":
            win.draw_mode = 1
        if out.suffix.lower() == ".mp4":
            import imageio_ffmpeg

            n = int(round((args.seconds or ses.scores.shape[0] / ses.rate) * args.fps))
            w, h = win.size
            writer = imageio_ffmpeg.write_frames(
                str(out), (w, h), fps=args.fps, codec="libx264", pix_fmt_out="yuv420p", quality=8,
                macro_block_size=2, ffmpeg_log_level="error",
            )  # fmt: skip
            writer.send(None)
            win.state.toggle_play()
            for _ in range(n):
                writer.send(np.ascontiguousarray(win.snapshot(dt=1.0 / args.fps)))
            writer.close()
            _console().print(f"{out}: the studio window, {n} frames at {args.fps:g} fps")
        else:
            Image.fromarray(win.snapshot()).save(out, format="PNG")
            _console().print(f"{out}: the studio window at frame {win.state.playback.frame}")
    finally:
        win.close()
    return 0


def cmd_perform(args: argparse.Namespace) -> int:
    """Open the studio window (or, with --headless, render the capture's playback to a video)."""
    if args.headless:
        if not args.output:
            raise CLIError("--headless renders to a file: give -o FILE.mp4")
        args.single = False
        args.window = False
        args.frame = 0
        args.coeffs = None
        if args.seconds is None:
            args.seconds = 10.0
        return cmd_render(args)
    import os

    from puppet.studio.window import StudioWindow

    ses = _session(args)
    _offer_recovery(args.library)
    rig = _rig(args, ses.model)
    if (
        not os.environ.get("DISPLAY")
        and not os.environ.get("WAYLAND_DISPLAY")
        and sys.platform.startswith("linux")
    ):
        rig.close()
        raise CLIError("no display: run with --headless --seconds S -o FILE.mp4, or start an X server (Xvfb)")
    try:
        win = StudioWindow(
            ses.model, ses.new_face, ses.scores, ses.rate, size=args.size, levels=args.levels,
            face_path=args.face or "new_face.npz", rig=rig, library=args.library,
        )  # fmt: skip
    except Exception as exc:  # pygame.error and GL context errors carry no common base
        rig.close()
        raise CLIError(f"cannot open the studio window: {exc}") from None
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
    con = _console()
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


def _rig(args: argparse.Namespace, model):
    """The devices and mapping of a live command: --device/--mapping, else what is connected, else the keyboard."""
    from devices import DeviceError
    from puppet.live.mapping import MappingError
    from puppet.live.rig import LiveRig, default_devices, shipped_mapping

    specs = list(args.device or [])
    mapping = args.mapping
    if not specs:
        specs, found, said = default_devices()
        mapping = mapping or found
        _console().print(said)
    if mapping is None:
        mapping = shipped_mapping(specs[0])
        if mapping is None:
            raise CLIError(f"no mapping for {specs[0]}: give --mapping FILE (facepuppet learn writes one)")
    try:
        return LiveRig(model, specs, mapping, rate=args.rate, wait=True)
    except (DeviceError, MappingError) as exc:
        raise CLIError(str(exc)) from None


def cmd_devices(args: argparse.Namespace) -> int:
    """List the controllers this machine can see, by kind, with the spec that opens each."""
    from rich.table import Table

    from devices import list_devices

    found, notes = list_devices(args.kind)
    table = Table(title="devices")
    for col in ("kind", "spec", "description"):
        table.add_column(col)
    for d in found:
        table.add_row(d.scheme, d.spec, d.description)
    con = _console()
    con.print(table)
    for n in notes:
        con.print(f"[dim]{n}[/]")
    return 0


def cmd_monitor(args: argparse.Namespace) -> int:
    """Show every event of the given devices as it arrives, like a MIDI monitor; --log writes JSON lines."""
    import json
    import time

    import devices

    specs = args.spec or ["keyboard://"]
    q = devices.EventQueue()
    opened = []
    con = _console()
    log = open(args.log, "a", encoding="utf-8") if args.log else None  # noqa: SIM115 - closed in finally
    try:
        for s in specs:
            opened.append(devices.open_device(s, q, wait=True))
        con.print(f"monitoring {', '.join(specs)} (Ctrl+C stops)")
        t0 = time.monotonic()
        end = None if args.seconds is None else t0 + args.seconds
        n = 0
        while end is None or time.monotonic() < end:
            ev = q.get(timeout=0.1)
            if ev is None:
                continue
            n += 1
            if log is not None:
                log.write(json.dumps(ev.to_json()) + "\n")
                log.flush()
            if ev.control == devices.STATUS:
                con.print(f"{ev.t - t0:9.3f}  {ev.device:<24} {'connected' if ev.value else 'DISCONNECTED'}")
            else:
                con.print(f"{ev.t - t0:9.3f}  {ev.device:<24} {ev.control:<16} {ev.value:+.4f}  {ev.kind}")
    except devices.DeviceError as exc:
        raise CLIError(str(exc)) from None
    except KeyboardInterrupt:
        pass
    finally:
        for d in opened:
            d.close()
        if log is not None:
            log.close()
    return 0


def cmd_learn(args: argparse.Namespace) -> int:
    """Bind the control that moves next to a target, and write (or add to) the mapping file."""
    import time

    import devices
    from puppet.live.learn import append_entry, detect_control

    q = devices.EventQueue()
    try:
        dev = devices.open_device(args.device, q, wait=True)
    except devices.DeviceError as exc:
        raise CLIError(str(exc)) from None
    con = _console()
    con.print(f"move the control for {args.target} on {args.device} (waiting {args.seconds:g} s)")
    try:
        found = detect_control(q, time.monotonic() + args.seconds)
    finally:
        dev.close()
    if found is None:
        raise CLIError(f"no control moved on {args.device} within {args.seconds:g} s")
    entry = append_entry(args.mapping, found, args.target, device=args.device if args.filter else None)
    con.print(f"{found.control} -> {args.target} written to {args.mapping}:\n{entry}")
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Record each serial sensor's raw range while the performer moves it, and write a calibration file."""
    from rich.live import Live

    import devices
    from devices.serial_device import calibrate
    from devices.serial_parse import Calibrator

    con = _console()
    con.print(f"move every sensor on {args.spec} through its whole range ({args.seconds:g} s)")
    cal = Calibrator()

    with Live(console=con, refresh_per_second=8, transient=True) as live:

        def progress(elapsed: float, c: Calibrator) -> None:
            ranges = ", ".join(f"{n} {lo:g}..{hi:g}" for n, (lo, hi) in sorted(c.ranges.items()))
            live.update(f"{elapsed:5.1f} s  {ranges}")

        try:
            result = calibrate(args.spec, args.seconds, progress, calibrator=cal)
        except devices.DeviceError as exc:
            raise CLIError(str(exc)) from None
    result.save(args.output)
    for name, r in sorted(result.controls.items()):
        con.print(f"  {name}: {r.raw_min:g} .. {r.raw_max:g}")
    if cal.unmoved():
        con.print(f"[yellow]did not move: {', '.join(cal.unmoved())}[/]")
    con.print(
        f"calibration written to {args.output}; use it with {args.spec.split('?')[0]}?calibration={args.output}"
    )
    return 0


def _record_model(args: argparse.Namespace):
    """The face model a recording is made with: --model, else the one fitted from --capture (or the default)."""
    from puppet.face.model import FaceModel

    if args.model:
        return FaceModel.load(args.model)
    args.face = None
    return _session(args).model


def cmd_record(args: argparse.Namespace) -> int:
    """Record a take headless: run the devices' engine at the rate for S seconds, journaling every frame."""
    import signal
    import threading

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from puppet.takes.library import TakeLibrary, record, take_metadata

    if not args.device:
        raise CLIError("record needs --device SPEC (repeatable), e.g. --device sim://mappings/sim_demo.toml")
    if not args.seconds > 0:
        raise CLIError(f"--seconds must be positive, got {args.seconds:g}")
    library = TakeLibrary(args.library)
    if args.output:
        path = Path(args.output)
        slate = args.slate or (path.name[: -len(".take")] if path.name.endswith(".take") else path.stem)
        if path.exists():
            raise CLIError(f"{path}: already exists, and a take is never overwritten; choose another name")
    else:
        slate = args.slate
        if slate is not None and library.path_for(slate).exists():
            raise CLIError(f"{library.path_for(slate)}: already exists; choose another --slate")
    model = _record_model(args)
    rig = _rig(args, model)
    con = _console()
    writer = None
    old_term = None
    if threading.current_thread() is threading.main_thread():

        def _stop(_signum, _frame):
            raise KeyboardInterrupt

        old_term = signal.signal(signal.SIGTERM, _stop)  # a polite kill finishes the take like Ctrl+C
    try:
        meta = take_metadata(
            model, rig.mapping, rig.specs, args.rate, slate or "", args.notes or "", [d.name for d in rig.devices]
        )
        try:
            if args.output:
                from puppet.takes.journal import JournalWriter

                writer = JournalWriter(path, meta, model.k)
            else:
                writer = library.create(meta, model.k, args.scene, args.shot, slate)
                path, slate = writer.path, writer.metadata["slate"]
        except (FileExistsError, ValueError) as exc:
            raise CLIError(f"cannot start the take: {exc}") from None
        except OSError as exc:
            raise CLIError(f"cannot write {exc.filename or path}: {exc.strerror}") from None
        expected = int(args.seconds * args.rate + 1e-6)
        con.print(
            f"recording {slate} to {path}: {args.seconds:g} s at {args.rate:g} Hz (Ctrl+C stops early)",
            markup=False,
            soft_wrap=True,
        )
        with Progress(
            TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("frames"),
            TimeElapsedColumn(), console=con, transient=False,
        ) as progress:  # fmt: skip
            task = progress.add_task(slate, total=expected)
            every = max(1, int(args.rate // 10))

            def on_frame(n: int, _t: float) -> None:
                if n % every == 0:
                    progress.update(task, completed=n)

            result = record(rig.engine, rig.events.drain, writer, args.seconds, on_frame=on_frame)
            progress.update(task, completed=result.frames)
        writer.close(result.summary())
    finally:
        if writer is not None and not writer.closed:
            writer.close({"aborted": "the recorder stopped on an error"})
        rig.close()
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
    con.print(f"take written to {path}", markup=False, soft_wrap=True)
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    """Finish crashed takes: the one named, or every unfinished take in the library; say what came back."""
    from puppet.takes.journal import JournalError, recover_journal
    from puppet.takes.library import TakeLibrary

    con = _console()
    if args.take:
        paths = [Path(args.take)]
        if not paths[0].exists():
            raise CLIError(f"{args.take}: no such take")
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
            failed.append(str(exc))
            con.print(str(exc), style="red", markup=False, soft_wrap=True)
            continue
        con.print(str(report), markup=False, soft_wrap=True)
    if failed:
        raise CLIError(f"{len(failed)} take(s) could not be recovered: {failed[0]}")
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
    from puppet.takes import edits
    from puppet.takes.journal import load_take, write_take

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
                raise CLIError(f"--retime takes a factor (1.5) or a duration (12s), got {args.retime!r}") from None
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
        raise CLIError(f"{args.take}: {exc}") from None
    write_take(out, args.output)
    op = out.metadata["edits"][-1]["op"]
    _console().print(
        f"{args.output}: {op} of {args.take}: {out.n_frames} frames at {out.rate:g} Hz, {out.duration:.3f} s",
        markup=False,
        soft_wrap=True,
    )
    return 0


def _add_take_commands(sub) -> None:
    """The recording subcommands: record (headless), recover, edit."""
    rc = sub.add_parser("record", help="record a take headless from devices, crash-safe")
    rc.add_argument(
        "--device", action="append", metavar="SPEC", help="a controller (repeatable), e.g. sim://script.toml"
    )
    rc.add_argument("--mapping", metavar="FILE", help="the mapping file (default: the device's shipped mapping)")
    rc.add_argument("--seconds", type=float, required=True, help="how long to record")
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


MESH_SUFFIXES = (".obj", ".ply", ".glb", ".gltf", ".stl", ".off")
"""Target file suffixes read as a mesh by ``facepuppet retarget`` (anything else is a capture)."""


def _json_map(path: str, what: str) -> dict:
    """A JSON object from ``path`` (a correspondence or landmarks file), as a CLIError when it is not one."""
    import json

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CLIError(f"{path}: no such {what} file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CLIError(f"{path}: not a JSON {what} file: {exc}") from None
    if not isinstance(data, dict) or not data:
        raise CLIError(f'{path}: a {what} file is a JSON object {{"MARKER": ...}}, one entry a marker')
    return data


def cmd_retarget(args: argparse.Namespace) -> int:
    """Carry the model onto another face: a capture's neutral frame (same markers) or a mesh bound to them."""
    from puppet.face.meshbind import bind_markers, load_mesh, mesh_model
    from puppet.face.retarget import retarget
    from puppet.live.stage import load_session

    try:
        model = load_session(None, args.model, None).model
    except ValueError as exc:
        if isinstance(exc, CaptureError | ModelError):
            raise
        raise CLIError(str(exc)) from None
    target = Path(args.target)
    out = Path(args.output)
    con = _console()
    names = model.names
    m = model.dim // 3
    if target.suffix.lower() in MESH_SUFFIXES:
        try:
            verts, faces = load_mesh(target)
        except FileNotFoundError:
            raise CLIError(f"{target}: no such mesh file") from None
        except Exception as exc:  # trimesh raises many kinds on a bad file
            raise CLIError(f"{target}: cannot read the mesh: {exc}") from None
        corr = _json_map(args.correspondence, "correspondence") if args.correspondence else None
        lms = _json_map(args.landmarks, "landmarks") if args.landmarks else None
        if corr is None and lms is None:
            raise CLIError(
                f"{target}: a mesh needs --correspondence FILE.json (every marker's vertex index, "
                '{"NOSE_TIP": 4, ...}) or --landmarks FILE.json (three or more markers, each a vertex index or '
                f"an [x, y, z] point on the mesh) to be bound; the model's markers are {', '.join(names[:6])}, ..."
            )
        try:
            if corr is not None:
                corr = {str(k): int(v) for k, v in corr.items()}
            binding = bind_markers(
                verts, faces, model.mean.reshape(m, 3), correspondence=corr, names=names, landmarks=lms
            )
            face = mesh_model(model, binding)
        except (KeyError, TypeError, ValueError) as exc:
            raise CLIError(f"{target}: cannot bind the markers: {exc.args[0] if exc.args else exc}") from None
        face.metadata["source_mesh"] = target.name
        face.save(out)
        rigid = int(np.sum(binding.falloff == 0.0))
        con.print(
            f"{out}: mesh face of {target.name}, {len(verts)} vertices, {len(faces)} triangles, "
            f"{len(binding.bound)} bound markers, {rigid} rigid vertices, k = {face.k}"
        )
        return 0
    from puppet.capture.formats import read_capture

    cap = read_capture(target, args.format)
    if not 0 <= args.frame < cap.n_frames:
        raise CLIError(f"--frame {args.frame} is outside {target.name} (0..{cap.n_frames - 1})")
    where = {n: i for i, n in enumerate(cap.names)}
    missing = [n for n in names if n not in where]
    if missing:
        raise CLIError(f"{target}: lacks the model's markers {', '.join(missing)}")
    neutral = cap.frames[args.frame][[where[n] for n in names]]
    gaps = [n for n, p in zip(names, neutral, strict=True) if not np.all(np.isfinite(p))]
    if gaps:
        raise CLIError(f"{target}: frame {args.frame} lacks {', '.join(gaps)}; choose another --frame")
    try:
        face = retarget(model, neutral)
    except ValueError as exc:
        raise CLIError(f"cannot retarget: {exc}") from None
    face.save(out)
    con.print(f"{out}: {m} markers retargeted onto frame {args.frame} of {target.name}, k = {face.k}")
    return 0


def _add_session_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--capture", metavar="FILE", help="capture to play (default: the embedded synthetic capture)")
    p.add_argument("--model", metavar="MODEL.npz", help="face model (default: fitted from the capture)")
    p.add_argument("--face", metavar="FACE.npz", help="the new face on the right (default: the shipped fox)")
    p.add_argument("--format", help="capture format when the extension does not say")
    p.add_argument("--size", type=_size, default=(1280, 720), help="pixels, WIDTHxHEIGHT (default 1280x720)")
    p.add_argument("--levels", type=int, default=3, help="surface subdivision level (default 3)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser for every subcommand."""
    p = argparse.ArgumentParser(prog="facepuppet", description="Real-time facial puppetry on a PCA face model.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    a = sub.add_parser("analyze", help="fit the PCA face of a capture and say what each component does")
    a.add_argument("file", nargs="?", help="capture file (default: the embedded synthetic capture)")
    a.add_argument("-o", "--output", metavar="MODEL.npz", help="write the face model")
    a.add_argument("--plot", metavar="PNG", help="scree plot and leading components drawn on the mean face")
    a.add_argument("--scores", metavar="CSV", help="each frame's coefficients (frame,time,pc1..pck, in sigma)")
    a.add_argument("--format", help="capture format when the extension does not say (text, trc, c3d, csv, ...)")
    a.add_argument("-k", type=int, help="number of components (default: enough for --variance)")
    a.add_argument("--variance", type=float, default=0.99, help="variance fraction to keep (default 0.99)")
    a.add_argument("--rigid", help="comma-separated rigid markers for head stabilisation")
    a.add_argument("--no-stabilise", action="store_true", help="keep head motion in the data")
    a.add_argument("--no-fill", action="store_true", help="do not fill gaps (fails when markers are missing)")
    a.add_argument("--show", type=int, default=5, help="components to describe (default 5)")
    a.add_argument("--progress", action="store_true", help="show a progress bar even for small files")
    a.set_defaults(func=cmd_analyze)

    c = sub.add_parser("convert", help="convert a capture between file formats")
    c.add_argument("input")
    c.add_argument("output")
    c.add_argument("--from", dest="from_format", help="input format when the extension does not say")
    c.add_argument("--to", dest="to_format", help="output format when the extension does not say")
    c.set_defaults(func=cmd_convert)

    r = sub.add_parser("render", help="render a PNG of one frame, or an MP4 of the capture, with no window")
    r.add_argument("-o", "--output", required=True, metavar="OUT.png|OUT.mp4")
    _add_session_args(r)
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
    _add_session_args(f)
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
    f.add_argument("--library", default="takes", help="take library folder for recordings (default takes/)")
    f.add_argument("--mode", choices=("surface", "wire"), default="surface", help=argparse.SUPPRESS)
    f.add_argument("--markers", action="store_true", help=argparse.SUPPRESS)
    f.set_defaults(func=cmd_perform)

    d = sub.add_parser("devices", help="list MIDI ports, gamepads, HID devices and serial ports")
    d.add_argument("--kind", action="append", help="only these kinds (midi, gamepad, hid, serial, ...)")
    d.set_defaults(func=cmd_devices)

    m = sub.add_parser("monitor", help="show live control events; --log writes them as JSON lines")
    m.add_argument("spec", nargs="*", help="device specs (default: the keyboard)")
    m.add_argument("--log", metavar="FILE.jsonl", help="append every event to this log (replay:// plays it)")
    m.add_argument("--seconds", type=float, help="stop after this long")
    m.set_defaults(func=cmd_monitor)

    lr = sub.add_parser("learn", help="bind the control that moves next to a target and write the mapping")
    lr.add_argument("--device", required=True, metavar="SPEC")
    lr.add_argument("--target", required=True, help="pc1, pc2, ... or pose:NAME")
    lr.add_argument("--mapping", required=True, metavar="FILE", help="mapping file to create or add to")
    lr.add_argument("--seconds", type=float, default=15.0, help="how long to wait for a control (default 15)")
    lr.add_argument("--filter", action="store_true", help="bind to this device only (a device key in the entry)")
    lr.set_defaults(func=cmd_learn)

    cb = sub.add_parser("calibrate", help="record a serial sensor's raw ranges and write a calibration file")
    cb.add_argument("spec", help="serial spec, e.g. serial:///dev/ttyACM0?baud=115200&channels=flex1..flex5")
    cb.add_argument("-o", "--output", default="calibration.toml", help="file to write (default calibration.toml)")
    cb.add_argument("--seconds", type=float, default=10.0, help="how long to record (default 10)")
    cb.set_defaults(func=cmd_calibrate)

    s = sub.add_parser("synth", help="write a synthetic capture from the face rig")
    s.add_argument("-o", "--output", required=True, help="output capture file (.trc, .c3d, .csv, .txt)")
    s.add_argument("--frames", type=int, default=2000)
    s.add_argument("--rate", type=float, default=15.0)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--format", help="output format when the extension does not say")
    s.set_defaults(func=cmd_synth)
    rt = sub.add_parser("retarget", help="carry the model onto another face: a capture's neutral or a mesh")
    rt.add_argument("--model", metavar="MODEL.npz", help="face model (default: the session model)")
    rt.add_argument("--target", required=True, metavar="NEUTRAL.trc|MESH.obj", help="a capture or a mesh")
    rt.add_argument("-o", "--output", required=True, metavar="FACE.npz", help="the face file to write")
    rt.add_argument("--frame", type=int, default=0, help="the capture frame that is the neutral (default 0)")
    rt.add_argument("--format", help="capture format when the extension does not say")
    rt.add_argument("--correspondence", metavar="FILE.json", help='a mesh: {"MARKER": vertex_index}, every marker')
    rt.add_argument(
        "--landmarks", metavar="FILE.json", help='a mesh: {"MARKER": vertex_index or [x, y, z]}, three or more'
    )
    rt.set_defaults(func=cmd_retarget)
    _add_take_commands(sub)
    from puppet.export.exports import add_export_command

    add_export_command(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``facepuppet`` script."""
    from devices.base import DeviceError
    from puppet.live.mapping import MappingError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (CaptureError, ModelError, CLIError, MappingError, DeviceError) as exc:
        print(f"facepuppet: error: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:
        print(f"facepuppet: error: {exc.filename}: no such file", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
