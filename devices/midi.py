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

Reading happens in a child process (:mod:`devices.midi_host`), which holds the rtmidi clients: rtmidi's JACK
threads have crashed whole processes under load, and a crash of the child is only a disconnect here (the
device reconnects with a fresh child; the take and the engine go on). In the child no Python runs in the MIDI
API's thread: rtmidi queues, the child's reader drains the queue and stamps each message with its arrival,
rebuilt from rtmidi's delta times on ``time.monotonic`` (one clock for every process), and this device's one
reader thread parses what comes through the pipe.

Going away: rtmidi says nothing when a port goes away, so while idle the child checks the port list every
:attr:`MidiInput.poll_interval` seconds; a vanished port is a disconnect, and the base class reconnects when a
port of that name comes back (a port removed and recreated within one interval is not noticed: rtmidi does not
show connections). A JACK server that stops is invisible to its clients (they go on listing the old ports), so
the reader also checks the server as libjack itself does before it opens a client: a connection to the
server's request socket, whose identity tells a restarted server from the old one. A stopped server is a
disconnect; the child is killed (its clients are never closed: libjack may have freed them), and the
reconnection waits, opening no client, until a server runs again. A JACK whose socket is not where JACK2 puts
it (PipeWire's) is not watched: its stops go unnoticed, as before.
"""

from __future__ import annotations

import contextlib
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

from .midi_host import APIS, HostError, HostGone, MidiHost, PortGone
from .midi_parse import MidiParser
from .midi_profiles import MidiProfile, find_profile, load_profile

MIDO_BACKEND = "mido.backends.rtmidi"
"""The mido backend that ``MIDO_BACKEND`` must name (facepuppet reads and writes MIDI through python-rtmidi
itself, as mido's rtmidi backend does, in a MIDI process of its own: :mod:`devices.midi_host`)."""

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


def _spec_name(port: str) -> str:
    return quote(port, safe=" :()'!*,;+=$@")


# ---- the device --------------------------------------------------------------------------------------------
class MidiInput(Device):
    """A MIDI input port (or a virtual one) as a facepuppet device; see the module's docstring for the spec."""

    scheme = "midi"
    poll_interval = 0.1
    """Seconds without a message after which the port, and a JACK server, are checked."""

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
        self._host: MidiHost | None = None
        self._host_server: JackServer | None = None  # the JACK server the child's clients belong to
        self._reading = False
        self._parser = MidiParser(self._fixed_profile, self.channel)
        self._failed: dict[str, tuple[float, str, JackServer | None]] = {}  # api -> (when, why, server)
        self._jack_seen: set[str] = set()  # JACK server sockets seen: one missing now means its server is down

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

    # ---- the MIDI process --------------------------------------------------------------------------------
    def _host_for(self, server: JackServer | None) -> MidiHost:
        """The child process that holds this device's rtmidi clients: a fresh one when there is none, it went,
        or its JACK server is not this one (the old one is killed: its clients belong to a server that went)."""
        host = self._host
        if host is not None and host.alive() and (server is None or self._host_server in (None, server)):
            if server is not None:
                self._host_server = server
            return host
        self._drop_host(kill=True)
        try:
            self._host = MidiHost()
        except OSError as exc:
            raise DeviceError(f"could not start the MIDI process: {exc}") from None
        self._host_server = server
        return self._host

    def _drop_host(self, kill: bool = False) -> None:
        host, self._host, self._host_server = self._host, None, None
        self._reading = False
        if host is not None:
            host.kill() if kill else host.close()

    def _call(self, server: JackServer | None, op: str, **args: object):
        try:
            return self._host_for(server).call(op, **args)
        except HostGone as exc:
            self._drop_host(kill=True)
            raise DeviceError(str(exc)) from None

    # ---- ports -------------------------------------------------------------------------------------------
    def _port_names(self, api: str) -> list[str]:
        server = self._server_for(api)
        failed = self._failed.get(api)
        if failed is not None and time.monotonic() - failed[0] < PROBE_RETRY_S and failed[2] == server:
            raise DeviceError(failed[1])
        try:
            names = self._call(server, "ports", api=api, kind="in")
        except HostError as exc:  # rtmidi.SystemError: the API's server or driver is not there
            why = f"MIDI through {API_LABELS[api]} is unavailable here: {exc}"
            self._failed[api] = (time.monotonic(), why, server)
            raise DeviceError(why) from None
        self._failed.pop(api, None)
        return list(names)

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
        host = self._host
        if host is not None and self._host_server is None and time.monotonic() - host.born > PROBE_RETRY_S:
            self._drop_host(kill=True)
        if not listed and problems:
            raise DeviceError(f"{self.spec.text}: " + "; ".join(problems))
        avail = ", ".join(listed) or "none connected"
        more = f" ({'; '.join(problems)})" if problems else ""
        raise DeviceError(f"no MIDI input port matches {self.query!r}; available: {avail}{more}")

    def _open_virtual(self) -> tuple[str, JackServer | None]:
        problems = []
        for api in self._candidate_apis():
            if api == "winmm":
                problems.append("WinMM has no virtual ports")
                continue
            try:
                server = self._server_for(api)
                self._call(server, "open_in", api=api, client=VIRTUAL_CLIENT, virtual=self.query)
            except DeviceError as exc:  # HostError (the child's reason) among them
                self._drop_host(kill=True)  # a half-opened client is not reused
                problems.append(f"{API_LABELS[api]}: {exc}")
                continue
            return api, server
        raise DeviceError(f"{self.spec.text}: could not open a virtual MIDI input: {'; '.join(problems)}")

    def _open_named(self, api: str, name: str) -> JackServer | None:
        server = self._server_for(api)
        try:
            opening = {"client": INPUT_CLIENT, "port": name, "label": INPUT_PORT, "poll": self.poll_interval}
            self._call(server, "open_in", api=api, **opening)
        except HostError as exc:
            self._drop_host(kill=True)
            if "went away" in str(exc):
                raise DeviceError(str(exc)) from None
            raise DeviceError(f"could not open MIDI input {name!r} ({API_LABELS[api]}): {exc}") from None
        return server

    # ---- Device ------------------------------------------------------------------------------------------
    def _connect(self) -> None:
        if self.virtual:
            api, server = self._open_virtual()
            name = f"{VIRTUAL_CLIENT}:{self.query}"
        else:
            api, name = self._find_port()
            server = self._open_named(api, name)
        profile = self._fixed_profile
        if self._auto_profile and not self.virtual:
            try:
                profile = find_profile(name)
            except DeviceError as exc:  # a broken shipped profile must not stop the device: raw names
                self.error = str(exc)
                profile = None
        with self._lock:
            self._host_server = server
            self._reading = True
            self.api, self.port_name, self.profile = api, name, profile
            self._parser = MidiParser(profile, self.channel)

    def _read(self) -> Iterable[ControlEvent]:
        """The events of the messages the MIDI process passed on, waiting up to ``poll_interval`` seconds for
        one; when none came, a check that the JACK server is still there (the process watches the port)."""
        host, parser, name = self._host, self._parser, self.name
        if host is None or not self._reading:
            raise DeviceDisconnected("the MIDI process is not running")
        try:
            got = host.messages(self.poll_interval)
        except (HostGone, PortGone) as exc:
            raise DeviceDisconnected(str(exc)) from None
        if not got:
            server = self._host_server
            if server is not None and not server.running():
                raise DeviceDisconnected("the JACK server stopped")
            return ()
        clock = self.clock
        shift = 0.0 if clock is time.monotonic else clock() - time.monotonic()
        out: list[ControlEvent] = []
        for t, data in got:
            for c, v, k in parser.feed(data):
                out.append(ControlEvent(name, c, v, t + shift, k))
        return out

    def _disconnect(self) -> None:
        with self._lock:
            server = self._host_server
            stopped = server is not None and not server.running()
            self._drop_host(kill=stopped)  # a server that stopped: its clients are not closed, only dropped

    def open(self, wait: bool = True) -> MidiInput:
        """Connect and start the reader thread (see :meth:`Device.open`); a failed open leaves no child behind."""
        try:
            super().open(wait)
        except BaseException:
            self._drop_host(kill=True)
            raise
        return self

    def close(self, timeout: float = 2.0) -> None:
        """Stop the reader and the MIDI process; safe to call twice."""
        super().close(timeout)
        with self._lock:
            self._drop_host()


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
    try:
        host = MidiHost()
    except OSError as exc:
        raise DeviceError(f"could not start the MIDI process: {exc}") from None
    try:
        for a in apis:
            try:
                names = list(host.call("ports", api=a, kind="in"))
            except HostError as exc:
                problems.append(f"MIDI through {API_LABELS[a]} is unavailable here: {exc}")
                continue
            except HostGone as exc:
                problems.append(f"could not list {API_LABELS[a]} MIDI ports: {exc}")
                host.kill()
                host = MidiHost()
                continue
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
    finally:
        host.close()
    if not found and problems:
        raise DeviceError("; ".join(problems))
    return found


def same_port(a: str, b: str) -> bool:
    """Whether two port names are one port, ignoring the ``client:port`` numbers ALSA appends (they change when
    a device is plugged in again)."""
    return _ALSA_ADDRESS.sub("", a) == _ALSA_ADDRESS.sub("", b)
