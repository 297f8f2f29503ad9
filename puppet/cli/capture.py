"""Commands on captures: analyze, convert, synth."""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from puppet.capture.weights import WeightCapture
from puppet.cli.common import console, stages
from puppet.errors import UsageError


def warn_capture(cap) -> None:
    """Say on stderr, in one line, what the reader found inconsistent in the file and coped with."""
    import sys

    warnings = (getattr(cap, "meta", None) or {}).get("warnings") or []
    if warnings:
        print(f"facepuppet: warning: {cap.source}: {'; '.join(warnings)}", file=sys.stderr)


def cmd_analyze(args: argparse.Namespace) -> int:
    """Fit the PCA face of a capture and report what each component does."""
    from rich.table import Table

    from puppet.errors import check_output_path

    for option, what in (("output", "model"), ("plot", "picture"), ("scores", "scores")):
        if getattr(args, option, None):
            check_output_path(getattr(args, option), what)  # said before the fit, not after it

    from puppet.capture.formats import read_capture
    from puppet.face.fit import build_model, describe, scores
    from puppet.resources import default_capture_path, resolve

    path = resolve("capture", args.file) if args.file else default_capture_path()
    size = path.stat().st_size if path.is_file() else 0
    con = console()
    with stages(args.progress or size > 2_000_000, 4) as step:
        step("reading")
        cap = read_capture(path, args.format)
        warn_capture(cap)
        if isinstance(cap, WeightCapture):
            step("fitting")
            return _analyze_rig(args, cap, path, con)
        if args.rig:
            step("solving")
            return _analyze_rig(args, _solve_onto_rig(cap, path, con), path, con)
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
                drop_unseen=not args.keep_unseen,
            )
        except ValueError as exc:
            raise UsageError(f"{path}: {exc}") from None
        step("describing")
        readings = describe(model, min(args.show, model.k))
        sc = scores(model, result.capture)
    from puppet.capture.landmarks import LandmarkLayout
    from puppet.face.fit import layout_for

    layout = layout_for(model.names)
    tracked = isinstance(layout, LandmarkLayout)
    what = f"landmarks ({layout.title} layout)" if tracked else "markers"
    con.print(
        f"[bold]{path.name}[/]: {cap.n_frames} frames, {cap.n_markers} {what}, {cap.rate:g} fps, {cap.units}",
        soft_wrap=True,
    )
    dropped = model.metadata.get("dropped") or []
    if dropped:
        named = _name_list(dropped, cap.names, layout)
        con.print(
            f"dropped {len(dropped)} marker(s) never seen in the capture: {named} (--keep-unseen refuses)",
            markup=False,
        )
    con.print(f"filled: {result.fill.summary()}")
    gaps = sorted(result.fill.by_marker().items(), key=lambda item: (-item[1][1], item[0]))
    shown = sorted(gaps) if len(gaps) <= GAP_LINES else gaps[: GAP_LINES - 1]
    for name, (ngaps, nframes) in shown:
        methods = sorted({g.method for g in result.fill.gaps if g.marker == name})
        con.print(f"  {name}: {ngaps} gap(s), {nframes} frame(s), {'/'.join(methods)}", markup=False)
    if len(shown) < len(gaps):
        rest = [name for name, _ in gaps[len(shown) :]]
        con.print(f"  and {len(rest)} more markers with gaps: {_name_list(rest, cap.names, layout)}", markup=False)
    if result.stabilised_on:
        con.print(f"head stabilised on: {_name_list(result.stabilised_on, model.names, layout)}", markup=False)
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
        tops = ", ".join(
            f"{layout.label(n)} ({n}) {d:.1f} {direction}" if tracked else f"{n} {d:.1f} {direction}"
            for n, d, direction in r.top_markers
        )
        con.print(f"[bold]PC{r.index}[/] ({r.variance_ratio * 100:.1f}%): {r.reading}")
        con.print(f"    moves most ({cap.units} per sigma): {tops}")
    from puppet.face.plot import plot_model

    _write_outputs(args, model, result.capture.times, sc, plot_model, con)
    return 0


GAP_LINES = 8
"""At most this many lines of markers with gaps in ``analyze``'s report (the worst first when there are more)."""

NAMES_SHOWN = 12
"""A list of marker names longer than this is summarised where ``analyze`` prints it."""


def _name_list(names: list[str], every: list[str], layout=None) -> str:
    """Marker names as ``analyze`` prints them, in a line: all of them when there are few, else "all 468
    landmarks", "the 12 rigid ones of the MediaPipe layout", or the first few and "and N more"."""
    from puppet.capture.landmarks import LandmarkLayout

    tracked = isinstance(layout, LandmarkLayout)
    noun = "landmarks" if tracked else "markers"
    if tracked and layout.rigid and set(names) == {n for n in layout.rigid if n in set(every)}:
        return f"the {len(names)} rigid ones of the {layout.title} layout"
    if len(names) <= NAMES_SHOWN:
        return ", ".join(names)
    if set(names) == set(every):
        return f"all {len(names)} {noun}"
    head = NAMES_SHOWN - 4
    return f"{', '.join(names[:head])} and {len(names) - head} more"


def _write_outputs(args: argparse.Namespace, model, times: np.ndarray, sc: np.ndarray, plot, con) -> None:
    """What ``analyze`` writes on request: the model (``-o``), the picture (``--plot``), each frame's
    coefficients (``--scores``: ``frame,time,pc1,...,pck`` in sigma)."""
    if args.output:
        model.save(args.output)
        con.print(f"model written to {args.output}")
    if args.plot:
        plot(model, args.plot, n_components=min(4, model.k))
        con.print(f"plot written to {args.plot}")
    if args.scores:
        with open(args.scores, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["frame", "time"] + [f"pc{i + 1}" for i in range(model.k)])
            for f in range(len(sc)):
                w.writerow([f, f"{times[f]:.6f}"] + [f"{v:.6f}" for v in sc[f]])
        con.print(f"scores written to {args.scores}")


def _solve_onto_rig(cap, path: Path, con) -> WeightCapture:
    """Solve a marker or landmark capture onto the shipped rig (each frame aligned rigidly, then the rig weights
    in [0, 1] by bounded least squares) and say how well the rig explains each marker."""
    from puppet.face.rig_solve import solve_capture

    result = solve_capture(cap)
    res = result.residual_mm
    per_marker = np.nanmean(res, axis=0)
    worst = np.argsort(-per_marker)[:5]
    con.print(
        f"solved onto the rig: {cap.n_frames} frames, {len(result.markers)} markers, mean residual "
        f"{result.mean_residual_mm:.2f} mm (worst: "
        + ", ".join(f"{result.markers[i]} {per_marker[i]:.2f}" for i in worst)
        + " mm)",
        markup=False,
        soft_wrap=True,
    )
    return result.to_weight_capture()


def _analyze_rig(args: argparse.Namespace, cap: WeightCapture, path: Path, con) -> int:
    """``analyze`` of a rig-weight capture (ARKit, Live Link Face): the PCA of the head's geometry through the
    shipped rig, each component read in rig weights and in words."""
    from rich.table import Table

    from puppet.face.fit import build_rig_model, describe_rig
    from puppet.face.rig import load_rig

    rig = load_rig()
    model, sc = build_rig_model(cap, rig, k=args.k, variance=args.variance)
    head = "head rotation kept" if cap.head is not None else "no head rotation"
    what = "rig weights (solved)" if getattr(args, "rig", False) else "ARKit weights"
    con.print(
        f"[bold]{path.name}[/]: {cap.n_frames} frames, {len(cap.names)} {what}, {cap.rate:g} fps, {head}",
        soft_wrap=True,
    )
    unmapped = model.metadata["rig"].get("unmapped") or []
    con.print(
        f"through the rig {model.metadata['rig']['name']}: {len(rig.names)} shapes, {len(rig.neutral)} vertices"
        + (f"; not on the rig: {', '.join(unmapped)}" if unmapped else ""),
        markup=False,
        soft_wrap=True,
    )
    table = Table(title=f"{model.k} components explain {model.explained_variance_ratio.sum() * 100:.2f}%")
    for col in ("PC", "variance %", "cumulative %", "sigma (mm, largest vertex)"):
        table.add_column(col, justify="right")
    cum = np.cumsum(model.explained_variance_ratio)
    scale = 10.0 if model.metadata.get("units") == "cm" else 1.0
    for i in range(model.k):
        largest = float(np.abs(model.components[i].reshape(-1, 3)).max() * model.stddev[i]) * scale
        table.add_row(
            str(i + 1), f"{model.explained_variance_ratio[i] * 100:.2f}", f"{cum[i] * 100:.2f}", f"{largest:.2f}"
        )
    con.print(table)
    for r in describe_rig(model, min(args.show, model.k)):
        tops = ", ".join(f"{n} {v:+.2f}" for n, v in r.top_shapes)
        con.print(f"[bold]PC{r.index}[/] ({r.variance_ratio * 100:.1f}%): {r.reading}", soft_wrap=True)
        con.print(f"    rig weights per sigma: {tops}", markup=False, soft_wrap=True)
    from puppet.face.plot import plot_rig_model

    _write_outputs(args, model, cap.times, sc, plot_rig_model, con)
    return 0


def cmd_convert(args: argparse.Namespace) -> int:
    """Convert a capture between formats."""
    from puppet.capture.formats import read_capture, write_capture
    from puppet.errors import check_output_path
    from puppet.resources import resolve

    check_output_path(args.output, "capture")
    cap = read_capture(resolve("capture", args.input), args.from_format)  # a shipped capture by name too
    warn_capture(cap)
    write_capture(cap, args.output, args.to_format)
    console().print(f"{args.input} -> {args.output}: {cap.n_frames} frames, {cap.n_markers} markers")
    return 0


def cmd_synth(args: argparse.Namespace) -> int:
    """Write a synthetic capture from the articulated face rig (the embedded default comes from here)."""
    from puppet.capture.formats import write_capture
    from puppet.capture.synth import synthesize
    from puppet.errors import check_output_path

    check_output_path(args.output, "capture")
    cap, _ = synthesize(n_frames=args.frames, rate=args.rate, seed=args.seed)
    write_capture(cap, args.output, args.format)
    console().print(f"{args.output}: {cap.n_frames} synthetic frames at {cap.rate:g} fps (seed {args.seed})")
    return 0


def add_commands(sub) -> None:
    """Register this group's subcommands."""
    a = sub.add_parser(
        "analyze", aliases=["analyse"], help="fit the PCA face of a capture and say what each component does"
    )
    a.add_argument("file", nargs="?", help="capture file (default: the embedded synthetic capture)")
    a.add_argument("-o", "--output", metavar="MODEL.npz", help="write the face model")
    a.add_argument("--plot", metavar="PNG", help="scree plot and leading components drawn on the mean face")
    a.add_argument("--scores", metavar="CSV", help="each frame's coefficients (frame,time,pc1..pck, in sigma)")
    a.add_argument("--format", help="capture format when the extension does not say (text, trc, c3d, csv, ...)")
    a.add_argument("-k", type=int, help="number of components (default: enough for --variance)")
    a.add_argument("--variance", type=float, default=0.99, help="variance fraction to keep (default 0.99)")
    a.add_argument("--rigid", help="comma-separated rigid markers for head stabilisation")
    a.add_argument(
        "--keep-unseen",
        action="store_true",
        help="refuse markers never seen in the capture instead of dropping them",
    )
    a.add_argument("--no-stabilise", action="store_true", help="keep head motion in the data")
    a.add_argument("--no-fill", action="store_true", help="do not fill gaps (fails when markers are missing)")
    a.add_argument(
        "--rig", action="store_true",
        help="solve a marker or landmark capture onto the realistic head first, and fit its geometry's PCA",
    )  # fmt: skip
    a.add_argument("--show", type=int, default=5, help="components to describe (default 5)")
    a.add_argument("--progress", action="store_true", help="show a progress bar even for small files")
    a.set_defaults(func=cmd_analyze)

    c = sub.add_parser("convert", help="convert a capture between file formats")
    c.add_argument("input")
    c.add_argument("output")
    c.add_argument("--from", dest="from_format", help="input format when the extension does not say")
    c.add_argument("--to", dest="to_format", help="output format when the extension does not say")
    c.set_defaults(func=cmd_convert)

    s = sub.add_parser("synth", help="write a synthetic capture from the face rig")
    s.add_argument("-o", "--output", required=True, help="output capture file (.trc, .c3d, .csv, .txt)")
    s.add_argument("--frames", type=int, default=2000)
    s.add_argument("--rate", type=float, default=15.0)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--format", help="output format when the extension does not say")
    s.set_defaults(func=cmd_synth)
