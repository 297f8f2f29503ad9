"""The OSC backend: Open Sound Control messages over UDP (TouchOSC, FaceOSC, a DAW, another program) through
python-osc.

``osc://127.0.0.1:9000`` listens on UDP port 9000 of the loopback interface; the default host is 127.0.0.1, so
that nothing outside the machine can drive the face unless the spec asks for another host (``osc://0.0.0.0:9000``
listens on every interface). Port 0 takes any free port (the device's ``.port`` says which). ``name`` renames the
device.

Each message's address is the control: ``/face/jaw 0.7`` is one event of control ``/face/jaw`` with value 0.7;
a message with several arguments gives ``/addr/0``, ``/addr/1``, ... by argument position. Values are taken as the
sender sends them, already normalised to the ranges of :class:`~devices.base.ControlEvent`; nothing is clipped or
rescaled here (a mapping can). Floats and ints become ``continuous`` events, booleans (OSC ``T``/``F``) 1/0
``button`` events; other arguments (strings, blobs, nil, arrays) and non-finite floats are ignored and counted.
"""

from __future__ import annotations

import contextlib
import math
import select
import socket
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import BlockingOSCUDPServer

from devices.base import Device, DeviceDisconnected, DeviceError, DeviceInfo, DeviceSpec, split_host_port
from devices.events import Clock, ControlEvent, EventQueue

__all__ = [
    "DEFAULT_HOST",
    "DEFAULT_PORT",
    "OscDevice",
    "OscStats",
    "enumerate_devices",
    "make_dispatcher",
    "message_events",
    "open_device",
    "parse_address",
]

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 9000
RECEIVE_BUFFER = 1 << 20
"""Bytes of UDP receive buffer asked for, so that a sender's burst waits instead of being dropped."""
MAX_BATCH = 256
"""Datagrams handled per read before the events go out, so that a flood cannot starve the queue."""


def parse_address(spec: DeviceSpec, default_port: int = DEFAULT_PORT) -> tuple[str, int]:
    """The ``(host, port)`` a spec listens on: ``127.0.0.1:9000``, ``:9000`` or ``9000`` (host 127.0.0.1),
    ``[::1]:9000``, a bare host (port ``default_port``, 9000); a malformed port is a DeviceError.
    """
    host, port_text = split_host_port(spec.target, DEFAULT_HOST)
    if not port_text:
        return host, default_port
    if not port_text.isdigit() or int(port_text) > 65535:
        raise DeviceError(f"{spec.text}: {port_text!r} is not a UDP port (0..65535; 0 takes any free port)")
    return host, int(port_text)


def message_events(device: str, address: str, args: Sequence[object], t: float) -> tuple[list[ControlEvent], list]:
    """The events of one OSC message, and the arguments it ignored (pure: no I/O, no clock).

    One argument gives control ``address``; several give ``address/0``, ``address/1``, ... by position (an
    ignored argument keeps its index unused). Values pass through unclipped.
    """
    events: list[ControlEvent] = []
    ignored: list = []
    single = len(args) == 1
    for i, arg in enumerate(args):
        control = address if single else f"{address}/{i}"
        if isinstance(arg, bool):
            events.append(ControlEvent(device, control, 1.0 if arg else 0.0, t, "button"))
        elif isinstance(arg, int | float) and math.isfinite(arg):
            events.append(ControlEvent(device, control, float(arg), t))
        else:
            ignored.append(arg)
    return events, ignored


def make_dispatcher(handle: Callable[..., None]) -> Dispatcher:
    """A python-osc Dispatcher that sends every message, whatever its address, to ``handle(address, *args)``.

    Bundles are delivered at once, not held until their time tag: a live face wants the newest value now.
    """
    dispatcher = Dispatcher(strict_timing=False)

    def default(address: str, *args: object) -> None:
        handle(address, *args)  # returns None: no reply is sent to the client

    dispatcher.set_default_handler(default)
    return dispatcher


@dataclass
class OscStats:
    """What an OSC device received, for its status line."""

    messages: int = 0
    events: int = 0
    ignored_args: int = 0
    bad_packets: int = 0
    last_ignored: str | None = None

    def counts(self) -> str:
        """What came in, the start of :meth:`summary` (a protocol over OSC counts its own units)."""
        return f"{self.messages} messages, {self.events} events"

    def summary(self, ignored: str = "arguments") -> str:
        """One line such as ``120 messages, 240 events, 1 argument ignored (last: /x 'hello')``."""
        text = self.counts()
        if self.ignored_args:
            text += f", {self.ignored_args} {ignored} ignored (last: {self.last_ignored})"
        if self.bad_packets:
            text += f", {self.bad_packets} datagrams not OSC"
        return text


class _Server(BlockingOSCUDPServer):
    """python-osc's blocking UDP server, counting non-OSC datagrams and keeping handler errors off stderr."""

    def __init__(self, address: tuple[str, int], dispatcher: Dispatcher, stats: OscStats):
        self.stats = stats
        self.last_error: str | None = None
        super().__init__(address, dispatcher, timeout=0)

    def verify_request(self, request, client_address) -> bool:
        ok = super().verify_request(request, client_address)
        if not ok:
            self.stats.bad_packets += 1
        return ok

    def handle_error(self, request, client_address) -> None:
        exc = sys.exc_info()[1]
        self.last_error = f"{type(exc).__name__}: {exc}"


class OscDevice(Device):
    """A UDP port receiving OSC messages, served on the base class's reader thread; close wakes it at once."""

    scheme = "osc"
    default_port = DEFAULT_PORT
    poll_timeout = 0.5
    """Seconds one read waits for a datagram before the reader loop looks again (close does not wait for it)."""

    def __init__(self, spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic):
        super().__init__(spec, events, clock, name=spec.param("name") or None)
        self.host, self.requested_port = parse_address(spec, self.default_port)
        self.port = self.requested_port
        """The UDP port listened on: the bound one once open (also when the spec asked for port 0)."""
        self.stats = OscStats()
        self._dispatcher = make_dispatcher(self._on_message)
        self._server: _Server | None = None
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._pending: list[ControlEvent] = []
        self._io_lock = threading.Lock()

    @property
    def address(self) -> tuple[str, int]:
        """The ``(host, port)`` listened on."""
        return self.host, self.port

    def _on_message(self, address: str, *args: object) -> None:
        events, ignored = message_events(self.name, address, args, self.clock())
        self.stats.messages += 1
        self.stats.events += len(events)
        if ignored:
            self.stats.ignored_args += len(ignored)
            self.stats.last_ignored = f"{address} {' '.join(repr(a)[:40] for a in ignored)}"
        self._pending.extend(events)

    # ---- the driver ----------------------------------------------------------------------------------------
    def _connect(self) -> None:
        # After a reconnect, a port-0 device tries the port it had, so that senders keep reaching it.
        ports = [self.port, self.requested_port] if self.port != self.requested_port else [self.port]
        server = None
        for i, port in enumerate(ports):
            try:
                server = _Server((self.host, port), self._dispatcher, self.stats)
                break
            except OSError as exc:
                if i == len(ports) - 1:
                    why = exc.strerror or str(exc)
                    hint = "; is another program listening there?" if port and "in use" in why else ""
                    raise DeviceError(
                        f"{self.spec.text}: cannot listen on UDP {self.host}:{port}: {why}{hint}"
                    ) from None
        assert server is not None
        with contextlib.suppress(OSError):  # room for bursts; the kernel caps it at net.core.rmem_max
            server.socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        wake_r, wake_w = socket.socketpair()
        wake_r.setblocking(False)
        wake_w.setblocking(False)
        with self._io_lock:
            self._server, self._wake_r, self._wake_w = server, wake_r, wake_w
        self.port = server.server_address[1]

    def _read(self) -> list[ControlEvent] | None:
        server, wake = self._server, self._wake_r
        if server is None or wake is None:
            raise DeviceDisconnected("not listening")
        try:
            ready, _, _ = select.select([server.socket, wake], [], [], self.poll_timeout)
            if wake in ready:
                while wake.recv(64):
                    pass
                return None
            for _ in range(MAX_BATCH):
                if not ready:
                    break
                server.handle_request()
                ready, _, _ = select.select([server.socket], [], [], 0)
        except BlockingIOError:
            return None
        except OSError as exc:
            raise DeviceDisconnected(f"UDP {self.host}:{self.port}: {exc}") from None
        events, self._pending = self._pending, []
        return events

    def _disconnect(self) -> None:
        with self._io_lock:
            server, wake_r, wake_w = self._server, self._wake_r, self._wake_w
            self._server = self._wake_r = self._wake_w = None
        for closeable in (wake_r, wake_w):
            if closeable is not None:
                closeable.close()
        if server is not None:
            server.server_close()

    def _interrupt(self) -> None:
        with self._io_lock:
            if self._wake_w is not None:
                with contextlib.suppress(OSError):  # full: the reader wakes anyway
                    self._wake_w.send(b"x")


def open_device(spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic) -> OscDevice:
    """An OSC listener for ``spec``, not yet opened (a malformed port raises DeviceError)."""
    return OscDevice(spec, events, clock)


def enumerate_devices() -> list[DeviceInfo]:
    """OSC has no discovery: one entry describing the default listener, for ``facepuppet devices``."""
    return [
        DeviceInfo(
            "osc",
            f"osc://{DEFAULT_HOST}:{DEFAULT_PORT}",
            f"OSC listener on UDP {DEFAULT_HOST}:{DEFAULT_PORT} (send /control value messages to it)",
        )
    ]
