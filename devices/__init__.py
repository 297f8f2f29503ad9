"""Device drivers: physical controllers (MIDI, gamepads, HID, serial sensors, OSC) and simulated ones.

Every device is named by a URL-like spec (``midi://nanoKONTROL2``, ``serial:///dev/ttyACM0?baud=115200``, ...)
and opened with :func:`open_device`; it then puts :class:`~devices.base.ControlEvent` values on an
:class:`~devices.base.EventQueue` from its own reader thread. Each kind of device is a backend module with two
functions, ``open_device(spec, events, clock)`` and ``enumerate_devices()``, imported only when used, so that a
missing system library (ALSA, hidapi) affects only that kind of device.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from importlib import import_module

from devices.base import (
    BACKENDS,
    Device,
    DeviceDisconnected,
    DeviceError,
    DeviceInfo,
    DeviceSpec,
    match_name,
    parse_spec,
)
from devices.events import STATUS, Clock, ControlEvent, EventQueue

__all__ = [
    "BACKENDS",
    "STATUS",
    "ControlEvent",
    "Device",
    "DeviceDisconnected",
    "DeviceError",
    "DeviceInfo",
    "DeviceSpec",
    "EventQueue",
    "KindReport",
    "list_devices",
    "match_name",
    "open_device",
    "parse_spec",
    "survey_devices",
]


def backend(scheme: str):
    """The backend module for a scheme (DeviceError naming the library when it cannot be imported)."""
    name = BACKENDS.get(scheme)
    if name is None:
        raise DeviceError(f"unknown device kind {scheme!r}; known: {', '.join(BACKENDS)}")
    try:
        return import_module(name)
    except ImportError as exc:
        raise DeviceError(f"{scheme} devices are unavailable here: {exc}") from None


def open_device(
    spec: str | DeviceSpec, events: EventQueue, clock: Clock = time.monotonic, wait: bool = True
) -> Device:
    """Open the device a spec names and start its reader thread; its events go to ``events``.

    With ``wait`` (the default) a device that is not connected raises DeviceError at once; without it the device
    starts disconnected and connects when it appears.
    """
    if isinstance(spec, str):
        spec = parse_spec(spec)
    device = backend(spec.scheme).open_device(spec, events, clock)
    return device.open(wait=wait)


@dataclass(frozen=True)
class KindReport:
    """What ``facepuppet devices`` says about one kind of device: what was found, and a note on why the kind
    cannot work here (a missing library, no permission) or how to name one that cannot be listed."""

    kind: str
    found: tuple[DeviceInfo, ...]
    note: str | None = None
    available: bool = True


KIND_LABELS: dict[str, str] = {
    "midi": "MIDI ports",
    "gamepad": "gamepads",
    "hid": "HID devices",
    "serial": "serial ports",
    "osc": "OSC listeners",
    "vmc": "VMC receivers",
    "sim": "simulated",
    "replay": "replayed logs",
}
"""Each kind ``facepuppet devices`` reports, by the first scheme of its backend, in its order."""

HINTS: dict[str, str] = {
    "sim": "scripts are files: sim://PATH.toml, or a shipped script such as sim://sim_demo",
    "replay": "logs are files: replay://LOG.jsonl (facepuppet monitor --log writes one)",
}
"""What to say for a kind whose devices are files, so that there is nothing to list."""


def survey_devices(kinds: list[str] | None = None) -> list[KindReport]:
    """Every kind of device (or those ``kinds`` name), each with what its backend sees now and, when it cannot
    work here or found nothing, the backend's reason."""
    reports: list[KindReport] = []
    seen: set[str] = set()
    for scheme, name in BACKENDS.items():
        schemes = {s for s, n in BACKENDS.items() if n == name}
        if (kinds and not schemes & set(kinds)) or name in seen:
            continue
        seen.add(name)
        notes: list[str] = []
        found: list[DeviceInfo] = []
        available = True
        try:
            mod = backend(scheme)
            found = list(mod.enumerate_devices())
            extra = getattr(mod, "availability_notes", None)
            if extra is not None:
                notes.extend(extra())
        except DeviceError as exc:
            notes.append(str(exc))
            available = False
        except Exception as exc:  # noqa: BLE001 - one broken backend must not hide the others
            notes.append(f"{KIND_LABELS.get(scheme, scheme)} are unavailable here: {exc}")
            available = False
        if available and scheme in HINTS:
            notes.append(HINTS[scheme])
        reports.append(KindReport(scheme, tuple(found), "; ".join(notes) or None, available))
    return reports


def list_devices(kinds: list[str] | None = None) -> tuple[list[DeviceInfo], list[str]]:
    """Every device each backend can see now, and a note for each backend that could not look (and why)."""
    found: list[DeviceInfo] = []
    notes: list[str] = []
    for r in survey_devices(kinds):
        found.extend(r.found)
        if not r.available and r.note:
            notes.append(r.note)
    return found, notes
