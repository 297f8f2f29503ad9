"""What every group of commands shares: the console, progress, option types and opening the stage and the rig."""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from puppet.errors import UsageError
from puppet.progress import progress


def console():
    """The console every command prints to (no syntax highlighting of numbers and paths). Printed to a file or a
    pipe, lines are not wrapped (rich wraps at 80 columns mid-phrase) and tables get room (COLUMNS, or 160)."""
    import os
    import sys

    from rich.console import Console

    if sys.stdout.isatty():
        return Console(highlight=False)
    width = int(os.environ["COLUMNS"]) if os.environ.get("COLUMNS", "").isdigit() else 160
    return Console(highlight=False, soft_wrap=True, width=width)


@contextmanager
def stages(enabled: bool, total: int) -> Iterator:
    """A progress bar over the named stages of a long job (hidden for small inputs); yields ``step(label)``."""
    with progress(total, "starting", enabled=enabled, transient=True) as bar:
        first = [True]

        def step(label: str) -> None:
            if not first[0]:
                bar.advance()
            first[0] = False
            bar.stage(label)

        yield step
        bar.update(total)


def size_arg(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 1280x720, got {text!r}") from None
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"size {text!r} is too small")
    return w, h


def coeff_arg(text: str, k: int) -> np.ndarray:
    try:
        c = np.array([float(v) for v in text.split(",")], dtype=np.float32)
    except ValueError:
        raise UsageError(f"--coeffs must be comma-separated numbers, got {text!r}") from None
    full = np.zeros(k, dtype=np.float32)
    full[: min(len(c), k)] = c[:k]
    return full


def render_error(exc: Exception) -> UsageError:
    return UsageError(f"cannot render: {exc}")


def add_stage_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--capture", metavar="FILE", help="capture to play (default: the embedded real performance)")
    p.add_argument("--model", metavar="MODEL.npz", help="face model (default: fitted from the capture)")
    p.add_argument("--face", metavar="FACE.npz", help="the new face on the right (default: the shipped fox)")
    p.add_argument("--format", help="capture format when the extension does not say")
    p.add_argument("--size", type=size_arg, default=(1280, 720), help="pixels, WIDTHxHEIGHT (default 1280x720)")
    p.add_argument("--levels", type=int, default=3, help="surface subdivision level (default 3)")
    p.add_argument(
        "--character", metavar="AVATAR.glb",
        help="your own character on the right (glTF .glb/.gltf or VRM with ARKit-named morph targets): the rig "
        "weights drive its targets and the capture's head rotation turns its head",
    )  # fmt: skip


def stage_from(args: argparse.Namespace):
    """The stage the session options name (``--capture``, ``--model``, ``--face``, ``--format``,
    ``--character``); a character's missing ARKit shapes are said once, in one line on stderr."""
    import sys

    from puppet.live.stage import open_stage

    character = getattr(args, "character", None)
    if character and getattr(args, "face", None):
        raise UsageError("--character and --face both name the right-hand face: give one of them")
    ses = open_stage(args.capture, args.model, args.face, args.format, character=character)
    if ses.character is not None and ses.character.missing:
        print(f"facepuppet: warning: {ses.character.missing_text()}", file=sys.stderr)
    return ses


def refuse_keyboard(specs, command: str) -> None:
    """The keyboard fader box reads its keys from the studio window: a command with no window that is given
    it would record silence, so it is an error that says where the keyboard works."""
    for spec in specs:
        if str(spec).split(":", 1)[0].lower() == "keyboard":
            raise UsageError(
                f"{spec}: the keyboard fader box reads keys from the studio window, and {command} has none; "
                "play it in `facepuppet perform` (R records a take), or give another --device (sim://sim_demo)"
            )


def rig_from(args: argparse.Namespace, model, say: bool = False, window: bool = True, command: str = ""):
    """The devices and mapping of a live command: --device/--mapping, else what is connected, else the keyboard.

    A device that is not connected is said before its mapping is asked for (with what is connected); with
    ``say``, one line per device says which mapping drives it. Without a ``window`` the keyboard is refused
    (it reads the window's keys), given or chosen by default."""
    import devices
    from puppet.live.rig import LiveRig, default_devices, shipped_mapping

    specs = list(args.device or [])
    mapping = args.mapping
    if not window:
        refuse_keyboard(specs, command or "this command")
    if not specs:
        specs, found, said = default_devices()
        if not window and specs == ["keyboard://"]:
            raise UsageError(
                f"no controller is connected, and {command or 'this command'} has no window for the keyboard: "
                "give --device SPEC (sim://sim_demo simulates one; facepuppet devices lists what is there)"
            )
        mapping = mapping or found
        console().print(said, markup=False)
    if mapping is None:
        mapping = shipped_mapping(specs[0])
        if mapping is None:
            for spec in specs:
                check_connected(spec)
            raise UsageError(f"no mapping for {specs[0]}: give --mapping FILE (facepuppet learn writes one)")
    try:
        rig = LiveRig(model, specs, mapping, rate=args.rate, wait=True)
    except devices.DeviceError as exc:
        spec = next((s for s in specs if str(exc).startswith(s)), None)
        raise UsageError(not_connected(spec, exc) if spec else str(exc)) from None
    if say:
        shown = _mapping_name(mapping)
        for spec in specs:
            console().print(f"{spec} -> {shown}", markup=False)
    return rig


CONNECTABLE = ("midi", "gamepad", "hid", "serial")
"""The kinds of device that are plugged in (and so can be missing); the others are files or listeners."""


def check_connected(spec: str) -> None:
    """Open and close the device ``spec`` names; a UsageError saying it is not connected (and what is) if not."""
    import devices

    try:
        devices.open_device(spec, devices.EventQueue(), wait=True).close()
    except devices.DeviceError as exc:
        raise UsageError(not_connected(spec, exc)) from None


def not_connected(spec: str, exc: Exception) -> str:
    """A device's open error as "SPEC is not connected: why", with the devices of its kind that are connected
    (unless the error lists them, or says the kind cannot work here)."""
    import devices

    text = str(exc)
    try:
        scheme = devices.parse_spec(spec).scheme
    except devices.DeviceError:
        return text
    if scheme not in CONNECTABLE:
        return text
    body = text.removeprefix(f"{spec}: ")
    if any(w in body for w in ("unavailable", "ermission", "connected")):
        return f"{spec}: {body}"
    text = f"{spec} is not connected: {body}"
    if "available:" in body:
        return text
    found, _ = devices.list_devices([scheme])
    there = [d.spec for d in found if d.scheme == scheme and "virtual:" not in d.spec]
    return f"{text}; connected: {', '.join(there) or 'none'}"


def _mapping_name(mapping) -> str:
    """How a mapping is named to the user: a shipped one by its name, a file as given."""
    from pathlib import Path

    from puppet.resources import mappings_dir

    if isinstance(mapping, Path) and mapping.parent == mappings_dir():
        return f"{mapping.name} (shipped)"
    return str(mapping)
