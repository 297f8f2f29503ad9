"""Commands on controllers: devices, monitor, learn, calibrate."""

from __future__ import annotations

import argparse

from puppet.cli.common import console
from puppet.errors import UsageError


def cmd_devices(args: argparse.Namespace) -> int:
    """List every kind of controller looked for, each with the devices found (and the spec that opens each), or
    "none found", and why a kind cannot work here."""
    from rich.table import Table
    from rich.text import Text

    from devices import BACKENDS, KIND_LABELS, survey_devices

    unknown = [k for k in args.kind or [] if k not in BACKENDS]
    if unknown:
        raise UsageError(f"unknown device kind {unknown[0]!r}; known: {', '.join(BACKENDS)}")
    table = Table(title="devices")
    for col in ("kind", "spec", "description"):
        table.add_column(col)
    notes = []
    for r in survey_devices(args.kind):
        label = KIND_LABELS.get(r.kind, r.kind)
        if not r.found:
            said = "none found" if r.available else "unavailable here"
            table.add_row(Text(label), Text("-"), Text(said), end_section=True)
        for i, d in enumerate(r.found):
            table.add_row(Text(label if i == 0 else ""), Text(d.spec), Text(d.description),
                          end_section=i == len(r.found) - 1)  # fmt: skip
        if r.note:
            notes.append(f"{label}: {r.note}")
    con = console()
    con.print(table)
    for n in notes:
        con.print(n, markup=False, style="dim")
    return 0


def cmd_monitor(args: argparse.Namespace) -> int:
    """Show every event of the given devices as it arrives, like a MIDI monitor; --log writes JSON lines."""
    import json
    import time

    import devices
    from puppet.cli.common import refuse_keyboard

    refuse_keyboard(args.spec or (), "monitor")
    specs = list(args.spec or ())
    if not specs:
        from puppet.live.rig import default_devices

        specs = [s for s in default_devices()[0] if not s.startswith("keyboard")]
        if not specs:
            raise UsageError(
                "no controller is connected to monitor: give a device spec (sim://sim_demo simulates one; "
                "facepuppet devices lists what is there)"
            )
    q = devices.EventQueue()
    opened = []
    con = console()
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
        raise UsageError(str(exc)) from None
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
        raise UsageError(str(exc)) from None
    con = console()
    con.print(f"move the control for {args.target} on {args.device} (waiting {args.seconds:g} s)", markup=False)
    try:
        found = detect_control(q, time.monotonic() + args.seconds)
    finally:
        dev.close()
    if found is None:
        raise UsageError(f"no control moved on {args.device} within {args.seconds:g} s")
    entry = append_entry(args.mapping, found, args.target, device=args.device if args.filter else None)
    con.print(f"{found.control} -> {args.target} written to {args.mapping}:\n{entry}", markup=False)
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Record each serial sensor's raw range while the performer moves it, and write a calibration file."""
    from rich.live import Live

    import devices
    from devices.serial_device import calibrate
    from devices.serial_parse import Calibrator
    from puppet.errors import check_output_path

    check_output_path(args.output, "calibration")  # said before the sensors are recorded, not after
    con = console()
    con.print(f"move every sensor on {args.spec} through its whole range ({args.seconds:g} s)")
    cal = Calibrator()

    with Live(console=con, refresh_per_second=8, transient=True) as live:

        def progress(elapsed: float, c: Calibrator) -> None:
            ranges = ", ".join(f"{n} {lo:g}..{hi:g}" for n, (lo, hi) in sorted(c.ranges.items()))
            live.update(f"{elapsed:5.1f} s  {ranges}")

        try:
            result = calibrate(args.spec, args.seconds, progress, calibrator=cal)
        except devices.DeviceError as exc:
            raise UsageError(str(exc)) from None
    result.save(args.output)
    for name, r in sorted(result.controls.items()):
        con.print(f"  {name}: {r.raw_min:g} .. {r.raw_max:g}")
    if cal.unmoved():
        con.print(f"[yellow]did not move: {', '.join(cal.unmoved())}[/]")
    con.print(
        f"calibration written to {args.output}; use it with {args.spec.split('?')[0]}?calibration={args.output}"
    )
    return 0


def add_commands(sub) -> None:
    """Register this group's subcommands."""
    d = sub.add_parser("devices", help="list MIDI ports, gamepads, HID devices and serial ports")
    d.add_argument("--kind", action="append", help="only these kinds (midi, gamepad, hid, serial, ...)")
    d.set_defaults(func=cmd_devices)

    m = sub.add_parser("monitor", help="show live control events; --log writes them as JSON lines")
    m.add_argument("spec", nargs="*", help="device specs (default: the connected controllers)")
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
