"""HID devices through hidapi: raw input reports decoded by a declarative profile (``devices/profiles/hid``).

Specs: ``hid://054c:09cc`` (USB vendor:product in hex; the first such device), ``hid://054c:09cc?serial=...``,
``hid://054c:09cc?profile=dualshock4`` (a profile by name, or ``?profile=my_glove.toml`` by path), or
``hid:///dev/hidraw3`` (a hidapi device path). Without ``?profile=`` the profile made for the device's VID/PID is
used; ``?name=`` names the device in its events (default ``hid:TARGET``, e.g. ``hid:054c:09cc``). The reader
thread reads with a short timeout, so a close is seen within :data:`READ_TIMEOUT_MS`; a read
error means the device went away, and it is reopened when its VID/PID (or path) comes back.

The transport is injectable: anything with hidapi's ``open(vendor_id, product_id, serial_number)``,
``open_path(path)``, ``read(max_length, timeout_ms)`` and ``close()`` (and, for path specs without a profile,
``enumerate()``), so that tests feed real report bytes without a device. hidapi is imported only when the
default transport is used.
"""

from __future__ import annotations

import contextlib
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol
from urllib.parse import quote

from devices.base import Device, DeviceDisconnected, DeviceError, DeviceInfo, DeviceSpec
from devices.events import Clock, ControlEvent, EventQueue

from .hid_report import HidProfile, ProfileError, ReportDecoder, find_profile, load_profiles, profile_for


@dataclass(frozen=True)
class HidDeviceInfo(DeviceInfo):
    """A listed HID device, with the name of the profile it would be read with (None: it has none)."""

    profile: str | None = None


READ_TIMEOUT_MS = 50
"""How long one read waits for a report: the longest a close waits for the reader thread."""

_VIDPID = re.compile(r"^([0-9a-fA-F]{1,4}):([0-9a-fA-F]{1,4})$")


class HidTransport(Protocol):
    """The part of a hidapi ``hid.device`` the driver uses."""

    def open(self, vendor_id: int = 0, product_id: int = 0, serial_number: str | None = None) -> None: ...

    def open_path(self, path: bytes) -> None: ...

    def read(self, max_length: int, timeout_ms: int = 0) -> list[int] | bytes: ...

    def close(self) -> None: ...


def _hid() -> Any:
    """The hidapi module (DeviceError when it, or the C library under it, is missing)."""
    try:
        import hid
    except ImportError as exc:
        raise DeviceError(f"hid devices are unavailable here: {exc} (install the hidapi package)") from None
    if not hasattr(hid, "device"):
        raise DeviceError(
            "hid devices are unavailable here: the installed 'hid' module is not hidapi's "
            "(uninstall the 'hid' package and install 'hidapi')"
        )
    return hid


class HidapiTransport:
    """The default transport: a fresh ``hid.device()`` for every open, closed on :meth:`close`."""

    def __init__(self) -> None:
        self._dev: Any = None

    def open(self, vendor_id: int = 0, product_id: int = 0, serial_number: str | None = None) -> None:
        dev = _hid().device()
        dev.open(vendor_id, product_id, serial_number)
        self._dev = dev

    def open_path(self, path: bytes) -> None:
        dev = _hid().device()
        dev.open_path(path)
        self._dev = dev

    def read(self, max_length: int, timeout_ms: int = 0) -> list[int]:
        if self._dev is None:
            raise OSError("the HID device is not open")
        return self._dev.read(max_length, timeout_ms)

    def close(self) -> None:
        dev, self._dev = self._dev, None
        if dev is not None:
            dev.close()

    def enumerate(self, vendor_id: int = 0, product_id: int = 0) -> list[dict]:
        return _hid().enumerate(vendor_id, product_id)


class HidDevice(Device):
    """One HID device read through a profile: each changed field of each input report becomes an event."""

    scheme = "hid"

    def __init__(
        self,
        spec: DeviceSpec,
        events: EventQueue,
        clock: Clock = time.monotonic,
        transport: HidTransport | None = None,
        profiles: dict[str, HidProfile] | None = None,
    ) -> None:
        super().__init__(spec, events, clock, name=spec.param("name") or f"hid:{spec.target}")
        self.transport: HidTransport = transport if transport is not None else HidapiTransport()
        self._profiles = profiles
        target = spec.target
        if not target:
            raise DeviceError(f"{spec.text}: name the device: hid://VID:PID (e.g. hid://054c:09cc) or hid://PATH")
        m = _VIDPID.match(target)
        self.vendor_id: int | None = int(m.group(1), 16) if m else None
        self.product_id: int | None = int(m.group(2), 16) if m else None
        self.path: bytes | None = None if m else target.encode()
        self._read_size = 64
        self.serial = spec.param("serial") or None
        self.profile: HidProfile | None = None
        self.decoder: ReportDecoder | None = None
        name = spec.param("profile")
        if name:
            self._use(find_profile(name, self._profiles))
        elif self.vendor_id is not None:
            found = profile_for(self.vendor_id, self.product_id, self._profiles)
            if found is None:
                raise DeviceError(self._no_profile(self.vendor_id, self.product_id))
            self._use(found)

    def _use(self, profile: HidProfile) -> None:
        self.profile = profile
        self.decoder = ReportDecoder(profile)
        self._read_size = max(64, profile.max_length)

    def _no_profile(self, vid: int, pid: int) -> str:
        known = ", ".join(sorted(self._profiles if self._profiles is not None else load_profiles())) or "none"
        return (
            f"{self.spec.text}: no HID profile for {vid:04x}:{pid:04x}; choose one with ?profile=NAME "
            f"(known: {known}) or write a .toml profile for it (see devices/profiles/hid/)"
        )

    def _describe(self) -> str:
        if self.path is not None:
            return f"HID device {self.path.decode(errors='replace')}"
        return f"HID device {self.vendor_id:04x}:{self.product_id:04x}"

    # ---- Device ------------------------------------------------------------------------------------------
    def _connect(self) -> None:
        try:
            if self.path is not None:
                self.transport.open_path(self.path)
            else:
                self.transport.open(self.vendor_id, self.product_id, self.serial)
        except (OSError, ValueError) as exc:
            raise DeviceError(
                f"{self.spec.text}: cannot open {self._describe()}: {exc}; is it plugged in, and may this user "
                "read it (on Linux, a udev rule for its hidraw node)?"
            ) from None
        if self.profile is None:
            try:
                self._use(self._profile_from_path())
            except DeviceError:
                self._disconnect()
                raise
        self.decoder.reset()

    def _profile_from_path(self) -> HidProfile:
        lister = getattr(self.transport, "enumerate", None)
        entries = lister() if lister is not None else []
        for d in entries:
            if d.get("path") == self.path:
                found = profile_for(d["vendor_id"], d["product_id"], self._profiles)
                if found is None:
                    raise DeviceError(self._no_profile(d["vendor_id"], d["product_id"]))
                return found
        raise DeviceError(
            f"{self.spec.text}: cannot tell which device this is; name its profile with ?profile=NAME"
        )

    def _read(self) -> list[ControlEvent]:
        try:
            data = self.transport.read(self._read_size, READ_TIMEOUT_MS)
        except (OSError, ValueError) as exc:
            raise DeviceDisconnected(f"{self._describe()}: read failed: {exc}") from None
        if not data:
            return []
        t = self.clock()
        return [ControlEvent(self.name, r.control, r.value, t, r.kind) for r in self.decoder.decode(data)]

    def _disconnect(self) -> None:
        with contextlib.suppress(Exception):  # closing a device that is already gone must not raise
            self.transport.close()


def open_device(
    spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic, transport: HidTransport | None = None
) -> HidDevice:
    """A HID device for ``spec`` (not yet opened); ``transport`` replaces hidapi (tests)."""
    return HidDevice(spec, events, clock, transport=transport)


def availability_notes(dev_dir: str = "/dev") -> list[str]:
    """Why HID devices may be missing from the list: on Linux, hidraw nodes this user may not read (hidapi
    skips them or cannot open them)."""
    import os
    from pathlib import Path

    nodes = sorted(Path(dev_dir).glob("hidraw*"))
    denied = [n.name for n in nodes if not os.access(n, os.R_OK | os.W_OK)]
    if not denied:
        return []
    return [
        f"no permission to read {len(denied)} of {len(nodes)} hidraw node(s) ({', '.join(denied[:4])}"
        f"{', ...' if len(denied) > 4 else ''}): add a udev rule for the device, or join its group"
    ]


def enumerate_devices(lister: Callable[[], list[dict]] | None = None) -> list[DeviceInfo]:
    """Every HID device hidapi sees (or ``lister`` returns, in ``hid.enumerate()``'s form), with a spec that
    opens it and the profile it would use (``.profile``)."""
    entries = (lister or _hid().enumerate)()
    try:
        profiles = load_profiles()
    except ProfileError as exc:
        profiles, broken = {}, str(exc)
    else:
        broken = ""
    count: dict[tuple[int, int], int] = {}
    for d in entries:
        key = (d["vendor_id"], d["product_id"])
        count[key] = count.get(key, 0) + 1
    out = []
    for d in entries:
        vid, pid = d["vendor_id"], d["product_id"]
        path = d.get("path", b"")
        path = path.decode(errors="replace") if isinstance(path, bytes) else str(path)
        # by VID:PID when that is unambiguous, else by path (a pad with several interfaces, two of one model)
        spec = f"hid://{vid:04x}:{pid:04x}" if count[vid, pid] == 1 else "hid://" + quote(path, safe="/:")
        try:
            profile = profile_for(vid, pid, profiles)
        except ProfileError:
            profile = None
        what = " ".join(s for s in (d.get("manufacturer_string"), d.get("product_string")) if s) or "HID device"
        if profile is not None:
            note = f"profile {profile.name}"
        else:
            note = f"no profile ({broken})" if broken else "no profile: add ?profile=NAME"
        out.append(
            HidDeviceInfo(
                "hid", spec, f"{what} [{vid:04x}:{pid:04x}] {path}, {note}", profile.name if profile else None
            )
        )
    return out
