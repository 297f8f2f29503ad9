"""The common device interface: control events, URL-like device specs, and the base class every driver extends.

As in mido, a backend is a module with a small common interface, and the base class owns what every driver would
otherwise get wrong: the lock, the closed state, the one named daemon reader thread, and reconnecting when a device
comes back. A driver only opens its transport, reads raw input and turns it into :class:`ControlEvent` values.
A disconnect is an event (``control == STATUS``) and a status, never an exception in the frame loop.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Iterable
from dataclasses import dataclass, field
from urllib.parse import parse_qsl, unquote, urlsplit

from devices.events import STATUS, Clock, ControlEvent, EventQueue
from puppet.errors import FacepuppetError


class DeviceError(FacepuppetError):
    """A device could not be found, opened or understood; the message names the device and what to do."""


class ProfileError(DeviceError):
    """A device profile file (MIDI or HID) is missing or wrong; the message names the file, the key and a fix."""


@dataclass(frozen=True)
class DeviceSpec:
    """A parsed device spec such as ``serial:///dev/ttyACM0?baud=115200`` or ``midi://nanoKONTROL2``.

    ``target`` is what follows ``scheme://`` up to the query (a port name, a path, ``host:port``); ``params``
    are the query's key/value pairs.
    """

    scheme: str
    target: str
    params: dict[str, str] = field(default_factory=dict)
    text: str = ""

    def param(self, key: str, default: str | None = None) -> str | None:
        return self.params.get(key, default)

    def int_param(self, key: str, default: int) -> int:
        raw = self.params.get(key)
        if raw is None:
            return default
        try:
            return int(raw, 0)
        except ValueError:
            raise DeviceError(f"{self.text}: {key}={raw!r} is not an integer") from None

    def float_param(self, key: str, default: float) -> float:
        raw = self.params.get(key)
        if raw is None:
            return default
        try:
            return float(raw)
        except ValueError:
            raise DeviceError(f"{self.text}: {key}={raw!r} is not a number") from None


BACKENDS: dict[str, str] = {
    "midi": "devices.midi",
    "gamepad": "devices.gamepad",
    "hid": "devices.hid_device",
    "serial": "devices.serial_device",
    "osc": "devices.osc",
    "vmc": "devices.vmc",
    "sim": "devices.sim",
    "keyboard": "devices.sim",
    "replay": "devices.replay",
}
"""The one registry of device schemes: each spec scheme and the backend module that opens it."""


def split_host_port(target: str, default_host: str = "127.0.0.1") -> tuple[str, str]:
    """A network spec's target as ``(host, port text)``: ``HOST:PORT``, ``:PORT`` or ``PORT`` (the default host),
    ``[::1]:PORT``, or a bare ``HOST`` (no port text). Pure text: each caller checks the port itself."""
    target = target.strip().rstrip("/")
    host, port_text = default_host, ""
    if target.startswith("["):
        inside, _, after = target[1:].partition("]")
        host = inside or default_host
        port_text = after.removeprefix(":")
    elif target.isdigit():
        port_text = target
    elif target.count(":") == 1:
        host_text, _, port_text = target.partition(":")
        host = host_text or default_host
    elif target:
        host = target
    return host, port_text


def parse_spec(text: str) -> DeviceSpec:
    """Parse a device spec ``scheme://target?key=value&...``; an unknown scheme is a DeviceError listing them."""
    if "://" not in text:
        raise DeviceError(f"{text!r} is not a device spec: write scheme://target, e.g. midi://nanoKONTROL2")
    try:
        parts = urlsplit(text)
    except ValueError as exc:  # e.g. an unbalanced "[" in a port name
        raise DeviceError(f"{text!r}: {exc}; quote odd characters in the name (%5B for [)") from None
    scheme = parts.scheme.lower()
    if scheme not in BACKENDS:
        raise DeviceError(f"{text}: unknown device kind {scheme!r}; known: {', '.join(BACKENDS)}")
    target = unquote(parts.netloc + parts.path)
    params = dict(parse_qsl(parts.query, keep_blank_values=True))
    return DeviceSpec(scheme, target, params, text)


def match_name(query: str, names: Iterable[str], what: str = "device") -> str:
    """The one name that ``query`` means: an exact match, else the only case-insensitive substring match.

    Several matches, or none, are a DeviceError that lists the candidates, so the user can be more specific.
    """
    names = list(names)
    if query in names:
        return query
    q = query.lower()
    hits = [n for n in names if q in n.lower()]
    if len(hits) == 1:
        return hits[0]
    if not hits:
        listed = ", ".join(repr(n) for n in names) or "none connected"
        raise DeviceError(f"no {what} matches {query!r}; available: {listed}")
    raise DeviceError(f"{query!r} matches several {what}s: {', '.join(repr(n) for n in hits)}; be more specific")


class DeviceDisconnected(Exception):
    """Raised inside a driver's reader when its device went away; the base class reports it and reconnects."""


class Device(ABC):
    """Base class of every driver: open, read on one named daemon thread, report, reconnect, close.

    Subclasses implement :meth:`_connect` (open the transport; raise DeviceError when it is not there),
    :meth:`_read` (block for input and return the events it made, or raise DeviceDisconnected), and
    :meth:`_disconnect` (close the transport; called from the reader thread, must not raise). They may also
    override :meth:`_interrupt` to wake a blocked :meth:`_read` at close.
    """

    scheme: str = ""
    reconnect_interval: float = 0.5

    def __init__(
        self, spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic, name: str | None = None
    ):
        self.spec = spec
        self.events = events
        self.clock = clock
        self.name = name or spec.target or spec.scheme
        self._lock = threading.RLock()
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None
        self._status = "closed"
        self.error: str | None = None

    # ---- public ------------------------------------------------------------------------------------------
    @property
    def status(self) -> str:
        """``"connecting"``, ``"open"``, ``"disconnected"`` (waiting to come back) or ``"closed"``."""
        return self._status

    @property
    def closed(self) -> bool:
        return self._closed.is_set()

    def open(self, wait: bool = True) -> Device:
        """Connect and start the reader thread. With ``wait``, a device that is not there raises DeviceError."""
        with self._lock:
            if self._thread is not None:
                return self
            self._closed.clear()
            if wait:
                self._connect()
                self._set_status("open")
            else:
                self._status = "connecting"
            self._thread = threading.Thread(
                target=self._run, args=(not wait,), name=f"facepuppet-{self.scheme}-{self.name}", daemon=True
            )
            self._thread.start()
        return self

    def close(self, timeout: float = 2.0) -> None:
        """Stop the reader thread and close the transport; safe to call twice."""
        with self._lock:
            if self._closed.is_set() and self._thread is None:
                return
            self._closed.set()
            self._interrupt()
            thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout)
        self._status = "closed"

    def __enter__(self) -> Device:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def emit(self, control: str, value: float, kind: str = "continuous", t: float | None = None) -> None:
        """Queue one event from this device, stamped now (or at ``t``)."""
        self.events.put(ControlEvent(self.name, control, float(value), self.clock() if t is None else t, kind))

    # ---- for subclasses ----------------------------------------------------------------------------------
    @abstractmethod
    def _connect(self) -> None: ...

    @abstractmethod
    def _read(self) -> Iterable[ControlEvent] | None: ...

    @abstractmethod
    def _disconnect(self) -> None: ...

    def _interrupt(self) -> None:  # noqa: B027 - optional hook, most drivers need nothing
        """Wake a reader blocked in :meth:`_read` so that it sees the close (default: nothing)."""

    # ---- the reader thread -------------------------------------------------------------------------------
    def _set_status(self, status: str) -> None:
        if status == self._status:
            return
        self._status = status
        if status in ("open", "disconnected"):
            self.emit(STATUS, 1.0 if status == "open" else 0.0, kind="status")

    def _run(self, connect_first: bool) -> None:
        connected = not connect_first
        while not self._closed.is_set():
            if not connected:
                try:
                    self._connect()
                except DeviceError as exc:
                    self.error = str(exc)
                    if self._status != "disconnected" and self._status != "connecting":
                        self._set_status("disconnected")
                    self._closed.wait(self.reconnect_interval)
                    continue
                connected = True
                self.error = None
                self._set_status("open")
            try:
                for event in self._read() or ():
                    self.events.put(event)
            except DeviceDisconnected as exc:
                if self._closed.is_set():
                    break
                self.error = str(exc) or "disconnected"
                self._disconnect()
                connected = False
                self._set_status("disconnected")
                self._closed.wait(self.reconnect_interval)
            except Exception as exc:  # noqa: BLE001 - a driver bug must not kill the thread silently
                if self._closed.is_set():
                    break
                self.error = f"{type(exc).__name__}: {exc}"
                self._disconnect()
                connected = False
                self._set_status("disconnected")
                self._closed.wait(self.reconnect_interval)
        if connected:
            self._disconnect()


@dataclass(frozen=True)
class DeviceInfo:
    """One device that ``facepuppet devices`` lists: its kind, a spec that opens it, and a description."""

    scheme: str
    spec: str
    description: str
