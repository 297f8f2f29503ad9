"""The MIDI backend: input ports through mido on python-rtmidi, with the MIDI API (JACK, ALSA, CoreMIDI, WinMM)
selectable, bytes parsed by :mod:`devices.midi_parse` and controls named by a profile.

Specs: ``midi://NAME?api=jack|alsa|coremidi|winmm&channel=N&profile=ID`` opens the input port NAME names (an
exact port name, or a substring that only one port contains); ``midi://virtual:NAME?api=jack`` opens a virtual
input port called NAME (client ``facepuppet``) that other software connects to and plays. ``channel`` (1-16)
drops the other channels; ``profile`` names a shipped profile, a ``.toml`` path, or ``none`` for raw names
(``cc7``); left out, the profile whose ``match`` fits the port name is used. The API is ``api=``, else the one
the ``MIDO_BACKEND`` environment variable names (``mido.backends.rtmidi/UNIX_JACK``), else rtmidi's default:
the first compiled API that starts here and has the port (unlike rtmidi itself, an API that fails to start,
such as ALSA without ``/dev/snd``, is skipped).

Events are stamped with the injected clock when rtmidi's callback delivers them. rtmidi says nothing when a
port goes away, so while idle the reader checks the port list every :attr:`MidiInput.poll_interval` seconds;
a vanished port is a disconnect, and the base class reconnects when a port of that name comes back.
"""

from __future__ import annotations

import contextlib
import os
import queue
import re
import time
from collections.abc import Iterable
from urllib.parse import quote

import mido
import rtmidi

from devices.base import Device, DeviceDisconnected, DeviceError, DeviceInfo, DeviceSpec, match_name
from devices.events import Clock, ControlEvent, EventQueue

from .midi_parse import MidiParser
from .midi_profiles import MidiProfile, find_profile, load_profile

MIDO_BACKEND = "mido.backends.rtmidi"
"""The mido backend facepuppet reads MIDI through."""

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

_WAKE = object()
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


def _new_probe(api: str) -> rtmidi.MidiIn:
    try:
        with _quiet_native():
            return rtmidi.MidiIn(getattr(rtmidi, f"API_{APIS[api]}"), name="facepuppet-probe")
    except Exception as exc:  # rtmidi.SystemError: the API's server or driver is not there
        raise DeviceError(f"MIDI through {API_LABELS[api]} is unavailable here: {exc}") from None


def _spec_name(port: str) -> str:
    return quote(port, safe=" :()'!*,;+=$@")


# ---- the device --------------------------------------------------------------------------------------------
class MidiInput(Device):
    """A MIDI input port (or a virtual one) as a facepuppet device; see the module's docstring for the spec."""

    scheme = "midi"
    poll_interval = 0.5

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
        self._port = None
        self._parser = MidiParser(self._fixed_profile, self.channel)
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._probes: dict[str, rtmidi.MidiIn] = {}
        self._probe_born: dict[str, float] = {}
        self._probe_failed: dict[str, tuple[float, str]] = {}  # api -> (when, why)
        self._next_poll = 0.0

    # ---- ports -------------------------------------------------------------------------------------------
    def _probe(self, api: str) -> rtmidi.MidiIn:
        probe = self._probes.get(api)
        if probe is None:
            failed = self._probe_failed.get(api)
            if failed is not None and time.monotonic() - failed[0] < PROBE_RETRY_S:
                raise DeviceError(failed[1])
            try:
                probe = self._probes[api] = _new_probe(api)
            except DeviceError as exc:
                self._probe_failed[api] = (time.monotonic(), str(exc))
                raise
            self._probe_failed.pop(api, None)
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
        if probe is not None:
            with contextlib.suppress(Exception):  # closing must not raise
                probe.delete()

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
        # a client of a JACK server that restarted keeps listing the old ports: start afresh now and then
        for api in list(self._probes):
            if time.monotonic() - self._probe_born.get(api, 0.0) > PROBE_RETRY_S:
                self._drop_probe(api)
        if not listed and problems:
            raise DeviceError(f"{self.spec.text}: " + "; ".join(problems))
        avail = ", ".join(listed) or "none connected"
        more = f" ({'; '.join(problems)})" if problems else ""
        raise DeviceError(f"no MIDI input port matches {self.query!r}; available: {avail}{more}")

    def _open_virtual(self) -> tuple[str, object]:
        apis = self._candidate_apis()
        problems = []
        for api in apis:
            if api == "winmm":
                problems.append("WinMM has no virtual ports")
                continue
            try:
                port = mido.Backend(MIDO_BACKEND, api=APIS[api]).open_input(
                    self.query, virtual=True, client_name=VIRTUAL_CLIENT, callback=self._on_message
                )
            except Exception as exc:  # noqa: BLE001 - rtmidi's errors are not one class
                problems.append(f"{API_LABELS[api]}: {exc}")
                continue
            return api, port
        raise DeviceError(f"{self.spec.text}: could not open a virtual MIDI input: {'; '.join(problems)}")

    # ---- Device ------------------------------------------------------------------------------------------
    def _connect(self) -> None:
        if self.virtual:
            api, port = self._open_virtual()
            name = f"{VIRTUAL_CLIENT}:{self.query}"
        else:
            api, name = self._find_port()
            try:
                port = mido.Backend(MIDO_BACKEND, api=APIS[api]).open_input(name, callback=self._on_message)
            except Exception as exc:  # noqa: BLE001 - OSError, rtmidi.SystemError, ...
                raise DeviceError(f"could not open MIDI input {name!r} ({API_LABELS[api]}): {exc}") from None
        profile = self._fixed_profile
        if self._auto_profile and not self.virtual:
            try:
                profile = find_profile(name)
            except DeviceError as exc:  # a broken shipped profile must not stop the device: raw names
                self.error = str(exc)
                profile = None
        with self._lock:
            self._port, self.api, self.port_name, self.profile = port, api, name, profile
            self._parser = MidiParser(profile, self.channel)
        self._next_poll = time.monotonic() + self.poll_interval

    def _on_message(self, msg: mido.Message) -> None:
        """rtmidi's callback (its own thread): stamp at arrival and hand the bytes to the reader."""
        self._inbox.put((self.clock(), msg.bytes()))

    def _read(self) -> Iterable[ControlEvent]:
        """The events of every message that came; after ``poll_interval`` seconds without one, check that the
        port is still listed (a message that comes proves it is)."""
        timeout = self._next_poll - time.monotonic()
        try:
            item = self._inbox.get(timeout=timeout) if timeout > 0 else self._inbox.get_nowait()
        except queue.Empty:
            self._check_port()
            self._next_poll = time.monotonic() + self.poll_interval
            return []
        self._next_poll = time.monotonic() + self.poll_interval
        out: list[ControlEvent] = []
        while item is not None:
            if item is not _WAKE:
                t, data = item
                out.extend(ControlEvent(self.name, c, v, t, k) for c, v, k in self._parser.feed(data))
            try:
                item = self._inbox.get_nowait()
            except queue.Empty:
                item = None
        return out

    def _check_port(self) -> None:
        if self.virtual or self.api is None:
            return
        try:
            names = self._port_names(self.api)
        except DeviceError as exc:
            raise DeviceDisconnected(str(exc)) from None
        if self.port_name not in names:
            raise DeviceDisconnected(f"MIDI port {self.port_name!r} went away")

    def _disconnect(self) -> None:
        with self._lock:
            port, self._port = self._port, None
        if port is not None:
            with contextlib.suppress(Exception):  # closing must not raise
                port.close()

    def _interrupt(self) -> None:
        self._inbox.put(_WAKE)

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
