"""The MIDI backend: input ports read through python-rtmidi, with the MIDI API (JACK, ALSA, CoreMIDI, WinMM)
selectable, bytes parsed by :mod:`devices.midi_parse` and controls named by a profile.

Specs: ``midi://NAME?api=jack|alsa|coremidi|winmm&channel=N&profile=ID`` opens the input port NAME names (an
exact port name, or a substring that only one port contains); ``midi://virtual:NAME?api=jack`` opens a virtual
input port called NAME (client ``facepuppet``) that other software connects to and plays. ``channel`` (1-16)
drops the other channels; ``profile`` names a shipped profile, a ``.toml`` path, or ``none`` for raw names
(``cc7``); left out, the profile whose ``match`` fits the port name is used. The API is ``api=``, else the one
the ``MIDO_BACKEND`` environment variable names (``mido.backends.rtmidi/UNIX_JACK``), else rtmidi's default:
the first compiled API that starts here and has the port (unlike rtmidi itself, an API that fails to start,
such as ALSA without ``/dev/snd``, is skipped).

Reading: no Python runs in the MIDI API's thread. rtmidi, given no callback, keeps what comes in its own C++
queue (:data:`QUEUE_SIZE` messages), filled by JACK's process callback (or ALSA's, CoreMIDI's input thread);
the device's one reader thread drains it, parses, and sleeps :data:`READ_SLEEP_S` when it is empty. A busy
interpreter (the engine, a render) therefore only delays the reader, and JACK's thread is never late waiting
for the GIL (it was, through mido's callback, and lost messages). Each event is stamped with its message's
arrival, rebuilt from rtmidi's delta times by :class:`~devices.midi_parse.ArrivalClock`, not with the moment
the reader got to it (that may be a GIL switch interval later).

Going away: rtmidi says nothing when a port goes away, so while idle the reader checks the port list every
:attr:`MidiInput.poll_interval` seconds; a vanished port is a disconnect, and the base class reconnects when a
port of that name comes back (a port removed and recreated within one interval is not noticed: rtmidi does not
show connections). A JACK server that stops is invisible to its clients (they go on listing the old ports), so
the reader also checks the server as libjack itself does before it opens a client: a connection to the
server's request socket, whose identity tells a restarted server from the old one. A stopped server is a
disconnect; the reconnection waits, opening no client, until a server runs again. The rtmidi clients of a
server that stopped are abandoned (:func:`abandon`), never closed: once any new client opens in the process,
libjack frees the old ones and closing one crashes the process (seen with jackd 1.9.21). A JACK whose socket
is not where JACK2 puts it (PipeWire's) is not watched: its stops go unnoticed, as before.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import re
import socket
import stat
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass
from urllib.parse import quote

import rtmidi

from devices.base import Device, DeviceDisconnected, DeviceError, DeviceInfo, DeviceSpec, match_name
from devices.events import Clock, ControlEvent, EventQueue

from .midi_parse import ArrivalClock, MidiParser
from .midi_profiles import MidiProfile, find_profile, load_profile

MIDO_BACKEND = "mido.backends.rtmidi"
"""The mido backend that ``MIDO_BACKEND`` must name (facepuppet reads input through python-rtmidi itself, as
mido's rtmidi backend does; ``facepuppet --send midi://`` writes through mido)."""

APIS: dict[str, str] = {
    "alsa": "LINUX_ALSA",
    "jack": "UNIX_JACK",
    "coremidi": "MACOSX_CORE",
    "winmm": "WINDOWS_MM",
}
"""The ``api=`` names and the mido/rtmidi API each means (``API_UNIX_JACK`` ...)."""

API_LABELS = {"alsa": "ALSA", "jack": "JACK", "coremidi": "CoreMIDI", "winmm": "WinMM"}
_ALIASES = {
    "core": "coremidi",
    "macosx_core": "coremidi",
    "windows_mm": "winmm",
    "unix_jack": "jack",
    "linux_alsa": "alsa",
}
VIRTUAL_PREFIX = "virtual:"
VIRTUAL_CLIENT = "facepuppet"
PROBE_RETRY_S = 5.0
"""An API that failed to start is not tried again for this long (each try may print the library's noise)."""
QUEUE_SIZE = 65536
"""Messages rtmidi's queue holds for the reader (a minute of a saturated 31.25 kbaud DIN cable)."""
READ_SLEEP_S = 0.0005
"""How long the reader sleeps when rtmidi's queue is empty."""
READ_BATCH = 4096
"""At most this many messages are parsed before their events are handed on."""
INPUT_CLIENT, INPUT_PORT = "facepuppet-in", "in"
"""The client and port names of the input that reads a named port."""

_ALSA_ADDRESS = re.compile(r"\s+\d+:\d+$")


# ---- the API -----------------------------------------------------------------------------------------------
def compiled_apis() -> list[str]:
    """The ``api=`` names this python-rtmidi was built with, in rtmidi's order of preference."""
    by_id = {getattr(rtmidi, f"API_{v}"): k for k, v in APIS.items() if hasattr(rtmidi, f"API_{v}")}
    return [by_id[a] for a in rtmidi.get_compiled_api() if a in by_id]


def api_name(text: str, where: str = "api") -> str:
    """The ``api=`` name (``jack``) that ``text`` means: ours, or mido's (``UNIX_JACK``); DeviceError otherwise."""
    key = text.strip().lower()
    key = _ALIASES.get(key, key)
    if key not in APIS:
        raise DeviceError(f"{where}={text!r} is not a MIDI API; write one of {', '.join(APIS)}")
    if key not in compiled_apis():
        raise DeviceError(
            f"{where}={text!r}: this python-rtmidi was built without {API_LABELS[key]}; "
            f"available: {', '.join(compiled_apis()) or 'none'}"
        )
    return key


def env_api() -> str | None:
    """The API the ``MIDO_BACKEND`` environment variable names (None when it is unset or names none)."""
    env = os.environ.get("MIDO_BACKEND", "").strip()
    if not env:
        return None
    backend, _, api = env.partition("/")
    if backend != MIDO_BACKEND:
        raise DeviceError(
            f"MIDO_BACKEND={env!r}: facepuppet reads MIDI through {MIDO_BACKEND}; "
            f"write e.g. MIDO_BACKEND={MIDO_BACKEND}/UNIX_JACK, or unset it"
        )
    return api_name(api, "MIDO_BACKEND API") if api else None


@contextlib.contextmanager
def _quiet_native():
    """Silence what ALSA and JACK print straight to file descriptor 2 when their server or driver is missing
    (our own DeviceError says it in one line instead)."""
    try:
        saved = os.dup(2)
        null = os.open(os.devnull, os.O_WRONLY)
    except OSError:
        yield
        return
    os.dup2(null, 2)
    os.close(null)
    try:
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


# ---- the JACK server ---------------------------------------------------------------------------------------
def jack_socket(server: str | None = None) -> str | None:
    """Where JACK2 puts the request socket of ``server`` (else ``JACK_DEFAULT_SERVER``, else ``default``), as
    libjack builds it: ``/dev/shm/jack_<server>_<uid>_0`` (``/tmp`` on macOS); None on Windows."""
    if os.name != "posix":
        return None
    name = server or os.environ.get("JACK_DEFAULT_SERVER") or "default"
    name = name.replace("/", "_").replace("\\", "_")
    folder = "/tmp" if sys.platform == "darwin" else "/dev/shm"
    return f"{folder}/jack_{name}_{os.geteuid()}_0"


def jack_server_id(path: str | None) -> tuple[int, int] | None:
    """The identity of the JACK server listening on the socket ``path`` (the socket's device and inode: a
    server that starts binds a new one), or None when none listens there. A connection that is opened and
    closed, as libjack's own server check does: the server says nothing and takes some microseconds."""
    if path is None:
        return None
    try:
        info = os.stat(path)
    except OSError:
        return None
    if not stat.S_ISSOCK(info.st_mode):
        return None
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(1.0)
    try:
        sock.connect(path)
    except (ConnectionRefusedError, FileNotFoundError):  # killed (the socket file stays) or stopped
        return None
    except OSError:  # a full backlog, a timeout: a server is there
        pass
    finally:
        sock.close()
    return (info.st_dev, info.st_ino)


@dataclass(frozen=True)
class JackServer:
    """The JACK server that clients were opened on: its socket and that socket's identity."""

    path: str
    ident: tuple[int, int]

    def running(self) -> bool:
        """Whether this same server still runs (False once it stopped, or another started under its name)."""
        return jack_server_id(self.path) == self.ident


_ABANDONED: list = []


def abandon(client: object) -> None:
    """Keep an rtmidi client of a JACK server that stopped, untouched, for the rest of the process.

    Closing it is not safe: when any client of this process opens after the server stopped, libjack frees the
    old clients, and rtmidi's close (or its destructor, when Python frees the object, at exit too) then uses
    freed memory. So the client is given a reference that is never dropped. What it holds (its queue, two
    megabytes for a reader) is lost once per server stop."""
    _ABANDONED.append(client)
    with contextlib.suppress(AttributeError):  # not CPython: the list alone holds it
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(client))


def _release(client: object, server: JackServer | None) -> None:
    """Close an rtmidi client, or abandon it when the JACK server it belongs to has stopped."""
    if server is not None and not server.running():
        abandon(client)
        return
    with contextlib.suppress(Exception):  # closing must not raise
        client.close_port()
    with contextlib.suppress(Exception):
        client.delete()


def _new_probe(api: str) -> rtmidi.MidiIn:
    try:
        with _quiet_native():
            return rtmidi.MidiIn(getattr(rtmidi, f"API_{APIS[api]}"), name="facepuppet-probe")
    except Exception as exc:  # rtmidi.SystemError: the API's server or driver is not there
        raise DeviceError(f"MIDI through {API_LABELS[api]} is unavailable here: {exc}") from None


def _spec_name(port: str) -> str:
    return quote(port, safe=" :()'!*,;+=$@")


# ---- the device --------------------------------------------------------------------------------------------
def _new_input(api: str, client_name: str) -> rtmidi.MidiIn:
    """An rtmidi input client in queue mode (no callback: rtmidi queues, the reader drains), ignoring SysEx,
    MIDI clock and active sensing (the parser skips them anyway)."""
    with _quiet_native():
        client = rtmidi.MidiIn(getattr(rtmidi, f"API_{APIS[api]}"), name=client_name, queue_size_limit=QUEUE_SIZE)
    client.ignore_types(sysex=True, timing=True, active_sense=True)
    return client


class MidiInput(Device):
    """A MIDI input port (or a virtual one) as a facepuppet device; see the module's docstring for the spec."""

    scheme = "midi"
    poll_interval = 0.1
    """Seconds without a message after which the reader checks that the port, and a JACK server, are there."""

    def __init__(self, spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic):
        super().__init__(spec, events, clock)
        self.virtual = spec.target.startswith(VIRTUAL_PREFIX)
        self.query = spec.target[len(VIRTUAL_PREFIX) :] if self.virtual else spec.target
        if not self.query:
            raise DeviceError(f"{spec.text}: name the port, e.g. midi://nanoKONTROL2 or midi://virtual:facepuppet")
        raw_api = spec.param("api")
        self.requested_api = api_name(raw_api) if raw_api else env_api()
        self.channel: int | None = None
        if spec.param("channel"):
            self.channel = spec.int_param("channel", 0)
            if not 1 <= self.channel <= 16:
                raise DeviceError(f"{spec.text}: channel={self.channel} is not a MIDI channel; write 1 to 16")
        ref = spec.param("profile")
        self._auto_profile = ref is None or ref == ""
        self._fixed_profile: MidiProfile | None = None
        if not self._auto_profile and ref.lower() not in ("none", "raw"):
            self._fixed_profile = load_profile(ref)
        self.profile: MidiProfile | None = self._fixed_profile
        self.api: str | None = None
        self.port_name: str | None = None
        self._port: rtmidi.MidiIn | None = None
        self._port_server: JackServer | None = None
        self._parser = MidiParser(self._fixed_profile, self.channel)
        self._stamps = ArrivalClock()
        self._probes: dict[str, rtmidi.MidiIn] = {}
        self._probe_server: dict[str, JackServer | None] = {}
        self._probe_born: dict[str, float] = {}
        self._probe_failed: dict[str, tuple[float, str, JackServer | None]] = {}  # api -> (when, why, server)
        self._jack_seen: set[str] = set()  # JACK server sockets seen: one missing now means its server is down
        self._next_poll = 0.0

    # ---- the JACK server ---------------------------------------------------------------------------------
    def _server_for(self, api: str) -> JackServer | None:
        """The JACK server a client opened now would belong to (None for another API, or a JACK that cannot be
        watched); DeviceError when a server that was seen is not running (a client would only fail, noisily)."""
        if api != "jack":
            return None
        path = jack_socket()
        ident = jack_server_id(path)
        if ident is None:
            if path in self._jack_seen:
                raise DeviceError("the JACK server is not running")
            return None
        self._jack_seen.add(path)
        return JackServer(path, ident)

    # ---- ports -------------------------------------------------------------------------------------------
    def _probe(self, api: str) -> rtmidi.MidiIn:
        server = self._server_for(api)
        probe = self._probes.get(api)
        if probe is not None:
            born = self._probe_server.get(api)
            if born is None or born == server:
                return probe
            self._drop_probe(api)  # a client of a server that stopped: abandoned
        failed = self._probe_failed.get(api)
        if failed is not None and time.monotonic() - failed[0] < PROBE_RETRY_S and failed[2] == server:
            raise DeviceError(failed[1])
        try:
            probe = self._probes[api] = _new_probe(api)
        except DeviceError as exc:
            self._probe_failed[api] = (time.monotonic(), str(exc), server)
            raise
        self._probe_failed.pop(api, None)
        self._probe_server[api] = server
        self._probe_born[api] = time.monotonic()
        return probe

    def _port_names(self, api: str) -> list[str]:
        try:
            return list(self._probe(api).get_ports())
        except DeviceError:
            raise
        except Exception as exc:  # noqa: BLE001 - a broken client: start a fresh one next time
            self._drop_probe(api)
            raise DeviceError(f"could not list {API_LABELS[api]} MIDI ports: {exc}") from None

    def _drop_probe(self, api: str) -> None:
        probe = self._probes.pop(api, None)
        server = self._probe_server.pop(api, None)
        if probe is not None:
            _release(probe, server)

    def _candidate_apis(self) -> list[str]:
        if self.requested_api:
            return [self.requested_api]
        if self.api:  # found there before: reconnect there
            return [self.api]
        return compiled_apis()

    def _find_port(self) -> tuple[str, str]:
        """The (api, port name) to open: the previous port if it is back, else the one port the query names."""
        problems: list[str] = []
        listed: list[str] = []
        for api in self._candidate_apis():
            try:
                names = self._port_names(api)
            except DeviceError as exc:
                problems.append(str(exc))
                continue
            if self.port_name is not None:
                again = [n for n in names if n == self.port_name] or [
                    n for n in names if same_port(n, self.port_name)
                ]
                if len(again) == 1:
                    return api, again[0]
            if any(self.query.lower() in n.lower() for n in names):
                return api, match_name(self.query, names, "MIDI input port")  # several: a DeviceError listing them
            listed += [f"{n!r} ({api})" for n in names]
        # a client of a JACK server that restarted keeps listing the old ports: where the server is not watched,
        # start afresh now and then
        for api in list(self._probes):
            unwatched = self._probe_server.get(api) is None
            if unwatched and time.monotonic() - self._probe_born.get(api, 0.0) > PROBE_RETRY_S:
                self._drop_probe(api)
        if not listed and problems:
            raise DeviceError(f"{self.spec.text}: " + "; ".join(problems))
        avail = ", ".join(listed) or "none connected"
        more = f" ({'; '.join(problems)})" if problems else ""
        raise DeviceError(f"no MIDI input port matches {self.query!r}; available: {avail}{more}")

    def _open_virtual(self) -> tuple[str, rtmidi.MidiIn, JackServer | None]:
        problems = []
        for api in self._candidate_apis():
            if api == "winmm":
                problems.append("WinMM has no virtual ports")
                continue
            try:
                server = self._server_for(api)
                client = _new_input(api, VIRTUAL_CLIENT)
            except Exception as exc:  # noqa: BLE001 - DeviceError, rtmidi's errors (not one class)
                problems.append(f"{API_LABELS[api]}: {exc}")
                continue
            try:
                client.open_virtual_port(self.query)
            except Exception as exc:  # noqa: BLE001
                _release(client, server)
                problems.append(f"{API_LABELS[api]}: {exc}")
                continue
            return api, client, server
        raise DeviceError(f"{self.spec.text}: could not open a virtual MIDI input: {'; '.join(problems)}")

    def _open_named(self, api: str, name: str) -> tuple[rtmidi.MidiIn, JackServer | None]:
        server = self._server_for(api)
        try:
            client = _new_input(api, INPUT_CLIENT)
        except Exception as exc:  # noqa: BLE001 - rtmidi.SystemError, ...
            raise DeviceError(f"could not open MIDI input {name!r} ({API_LABELS[api]}): {exc}") from None
        try:
            names = list(client.get_ports())
            if name not in names:
                raise DeviceError(f"MIDI port {name!r} went away")
            client.open_port(names.index(name), INPUT_PORT)
        except Exception as exc:  # noqa: BLE001
            _release(client, server)
            if isinstance(exc, DeviceError):
                raise
            raise DeviceError(f"could not open MIDI input {name!r} ({API_LABELS[api]}): {exc}") from None
        return client, server

    # ---- Device ------------------------------------------------------------------------------------------
    def _connect(self) -> None:
        if self.virtual:
            api, port, server = self._open_virtual()
            name = f"{VIRTUAL_CLIENT}:{self.query}"
        else:
            api, name = self._find_port()
            port, server = self._open_named(api, name)
        profile = self._fixed_profile
        if self._auto_profile and not self.virtual:
            try:
                profile = find_profile(name)
            except DeviceError as exc:  # a broken shipped profile must not stop the device: raw names
                self.error = str(exc)
                profile = None
        with self._lock:
            self._port, self._port_server = port, server
            self.api, self.port_name, self.profile = api, name, profile
            self._parser = MidiParser(profile, self.channel)
            self._stamps = ArrivalClock()  # rtmidi's deltas start again at a new port
        self._release_probes()  # the reading client lists the ports now: one client in JACK's graph, not two
        self._next_poll = time.monotonic() + self.poll_interval

    def _read(self) -> Iterable[ControlEvent]:
        """The events of every message rtmidi has queued; when none came, a short sleep, and after
        ``poll_interval`` seconds without one a check that the port (and its JACK server) is still there."""
        port, parser, stamps, clock, name = self._port, self._parser, self._stamps, self.clock, self.name
        out: list[ControlEvent] = []
        taken = 0
        while taken < READ_BATCH:
            got = port.get_message()
            if got is None:
                break
            taken += 1
            data, delta = got
            t = stamps.stamp(delta, clock())
            for c, v, k in parser.feed(data):
                out.append(ControlEvent(name, c, v, t, k))
        now = time.monotonic()
        if taken:
            self._next_poll = now + self.poll_interval
        elif now >= self._next_poll:
            self._check_port()
            self._next_poll = time.monotonic() + self.poll_interval
        else:
            time.sleep(READ_SLEEP_S)
        return out

    def _check_port(self) -> None:
        server = self._port_server
        if server is not None and not server.running():
            raise DeviceDisconnected("the JACK server stopped")
        if self.virtual or self._port is None:
            return
        try:
            names = list(self._port.get_ports())
        except Exception as exc:  # noqa: BLE001 - rtmidi's errors are not one class
            raise DeviceDisconnected(f"could not list {API_LABELS[self.api]} MIDI ports: {exc}") from None
        if self.port_name not in names:
            raise DeviceDisconnected(f"MIDI port {self.port_name!r} went away")

    def _disconnect(self) -> None:
        with self._lock:
            port, server = self._port, self._port_server
            self._port = self._port_server = None
        if port is not None:
            _release(port, server)

    def open(self, wait: bool = True) -> MidiInput:
        """Connect and start the reader thread (see :meth:`Device.open`); a failed open leaves no client behind."""
        try:
            super().open(wait)
        except BaseException:
            self._release_probes()
            raise
        return self

    def close(self, timeout: float = 2.0) -> None:
        """Stop the reader, close the port and the port-listing clients; safe to call twice."""
        super().close(timeout)
        self._release_probes()

    def _release_probes(self) -> None:
        for api in list(self._probes):
            self._drop_probe(api)


# ---- the backend interface ---------------------------------------------------------------------------------
def open_device(spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic) -> MidiInput:
    """A MIDI input device for ``spec`` (not yet opened); a bad api, channel or profile is a DeviceError now."""
    return MidiInput(spec, events, clock)


def enumerate_devices() -> list[DeviceInfo]:
    """Every MIDI input port of every API that works here (or only MIDO_BACKEND's), with its profile, and one
    virtual input per API that has them; DeviceError when no API works."""
    api = env_api()
    apis = [api] if api else compiled_apis()
    found: list[DeviceInfo] = []
    problems: list[str] = []
    for a in apis:
        try:
            probe = _new_probe(a)
        except DeviceError as exc:
            problems.append(str(exc))
            continue
        try:
            names = list(probe.get_ports())
        except Exception as exc:  # noqa: BLE001
            problems.append(f"could not list {API_LABELS[a]} MIDI ports: {exc}")
            continue
        finally:
            probe.delete()
        for name in names:
            try:
                profile = find_profile(name)
            except DeviceError:
                profile = None
            what = f"MIDI input {name!r} ({API_LABELS[a]})"
            if profile is not None:
                what += f", profile {profile.id} ({profile.name})"
            found.append(DeviceInfo("midi", f"midi://{_spec_name(name)}?api={a}", what))
        if a != "winmm":
            found.append(
                DeviceInfo(
                    "midi",
                    f"midi://{VIRTUAL_PREFIX}{VIRTUAL_CLIENT}?api={a}",
                    f"a virtual MIDI input ({API_LABELS[a]}) that other software can connect to and play",
                )
            )
    if not found and problems:
        raise DeviceError("; ".join(problems))
    return found


def same_port(a: str, b: str) -> bool:
    """Whether two port names are one port, ignoring the ``client:port`` numbers ALSA appends (they change when
    a device is plugged in again)."""
    return _ALSA_ADDRESS.sub("", a) == _ALSA_ADDRESS.sub("", b)
