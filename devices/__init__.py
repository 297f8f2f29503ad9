"""Device drivers: physical controllers (MIDI, gamepads, HID, serial sensors, OSC) and simulated ones.

Every device is named by a URL-like spec (``midi://nanoKONTROL2``, ``serial:///dev/ttyACM0?baud=115200``, ...)
and opened with :func:`open_device`; it then puts :class:`~devices.base.ControlEvent` values on an
:class:`~devices.base.EventQueue` from its own reader thread. Each kind of device is a backend module with two
functions, ``open_device(spec, events, clock)`` and ``enumerate_devices()``, imported only when used, so that a
missing system library (ALSA, hidapi) affects only that kind of device.
"""

from __future__ import annotations

import time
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
    "list_devices",
    "match_name",
    "open_device",
    "parse_spec",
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


def list_devices(kinds: list[str] | None = None) -> tuple[list[DeviceInfo], list[str]]:
    """Every device each backend can see now, and a note for each backend that could not look (and why)."""
    found: list[DeviceInfo] = []
    notes: list[str] = []
    seen = set()
    for scheme, name in BACKENDS.items():
        if (kinds and scheme not in kinds) or name in seen:
            continue
        seen.add(name)
        try:
            found.extend(backend(scheme).enumerate_devices())
        except DeviceError as exc:
            notes.append(str(exc))
        except Exception as exc:  # noqa: BLE001 - one broken backend must not hide the others
            notes.append(f"{scheme}: could not list devices: {exc}")
    return found, notes
