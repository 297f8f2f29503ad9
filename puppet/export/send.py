"""Live output: each frame's face sent on to other programs while it plays, over VMC, plain OSC or MIDI.

A sender is named by a URL-like spec, as devices are:

* ``vmc://HOST:PORT`` (default ``127.0.0.1:39539``): the VMC protocol over OSC/UDP, a bundle a frame with the 52
  ARKit blendshapes (``/VMC/Ext/Blend/Val JawOpen 0.42`` ..., then ``/VMC/Ext/Blend/Apply``) and the head bone
  when the frame has a head rotation: what a VMC receiver (VSeeFace's, for one) takes from a face tracker.
  ``?ok=0`` and ``?time=0`` leave out ``/VMC/Ext/OK 1`` and ``/VMC/Ext/T``. Needs a model with a rig.
* ``osc://HOST:PORT`` (default ``127.0.0.1:9000``): plain OSC, a bundle a frame with ``/facepuppet/pc1`` ..
  (the coefficients in sigma), ``/facepuppet/arkit/JawOpen`` .. when the model has a rig, ``/facepuppet/head``
  and ``/facepuppet/time``; ``?prefix=/face`` changes the prefix.
* ``midi://virtual:NAME`` (a virtual output port ``facepuppet:NAME`` other software connects to) or
  ``midi://NAME`` (another program's existing input port, by a unique part of its name): the coefficients as
  control changes, component i on CC ``cc + i`` (``?cc=1``), -limit..+limit sigma onto 0..16383 as a 14-bit pair
  (MSB on CC n, LSB on CC n + 32), or 0..127 with ``?bits=7``; ``?channel=1``, ``?api=jack`` as for MIDI input.

A host is used as given; none means 127.0.0.1, so nothing leaves the machine unless the spec says where.

:meth:`Sender.send` never blocks the frame loop: it puts the frame on a short queue (the oldest frame is dropped
when it is full, and counted) and one named daemon thread per destination builds and sends it. A destination
that is down (nothing listening on the UDP port, a MIDI port that is not there) costs a failed send and no wait;
its :attr:`Sender.error` says why, :meth:`Sender.new_error` hands it out once, and the sender keeps trying.
"""

from __future__ import annotations

import contextlib
import queue
import socket
import threading
import time
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from urllib.parse import parse_qsl, unquote, urlsplit

import numpy as np

from puppet.capture.arkit import ARKIT_NAMES, arkit_from_rig
from puppet.errors import UsageError
from puppet.export.vmc import OSC_PREFIX, OscFrames, VmcFrames
from puppet.face.model import FaceModel

DEFAULT_HOST = "127.0.0.1"
VMC_PORT = 39539
"""VMC's usual port: VSeeFace's and VMagicMirror's receivers listen there by default."""
OSC_PORT = 9000
"""The plain OSC default: where ``osc://`` input devices listen, so ``facepuppet monitor osc://`` shows it."""
QUEUE_FRAMES = 8
"""Frames a sender holds before it drops the oldest (8 frames: 0.13 s at 60 Hz)."""
RETRY_S = 1.0
"""Seconds between tries to reach a destination that could not be opened (a MIDI port that is not there)."""
RECOVER_S = 1.0
"""A destination that failed is up again after this long without a failed send."""

SCHEMES: dict[str, str] = {
    "vmc": "vmc://HOST:PORT (VMC over OSC/UDP, default 127.0.0.1:39539)",
    "osc": "osc://HOST:PORT (plain OSC over UDP, default 127.0.0.1:9000)",
    "midi": "midi://virtual:NAME or midi://PORT (control changes)",
}
"""The sender schemes and how each is written."""

_PARAMS: dict[str, tuple[str, ...]] = {
    "vmc": ("ok", "time"),
    "osc": ("prefix",),
    "midi": ("bits", "channel", "cc", "api"),
}


class SendError(UsageError):
    """A sender spec that cannot work: the message names the spec and what to write instead."""


class DestinationDown(Exception):
    """Raised by a destination when a frame could not go out; ``reopen`` asks for the destination to be opened
    again before the next frame (a port that went away), else the next frame simply tries again."""

    def __init__(self, message: str, reopen: bool = False) -> None:
        super().__init__(message)
        self.reopen = reopen


@dataclass(frozen=True)
class SendSpec:
    """A parsed sender spec: ``scheme``, ``target`` (``host:port`` or a port name), ``params``, the ``text``."""

    scheme: str
    target: str
    params: dict[str, str] = field(default_factory=dict)
    text: str = ""

    def error(self, message: str) -> SendError:
        return SendError(f"{self.text}: {message}")

    def flag(self, key: str, default: bool) -> bool:
        raw = self.params.get(key)
        if raw is None:
            return default
        value = raw.strip().lower()
        if value in ("", "1", "true", "yes", "on"):
            return True
        if value in ("0", "false", "no", "off"):
            return False
        raise self.error(f"{key}={raw!r} is not on or off; write {key}=1 or {key}=0")

    def int_param(self, key: str, default: int, lo: int, hi: int) -> int:
        raw = self.params.get(key)
        if raw is None:
            return default
        try:
            value = int(raw, 0)
        except ValueError:
            raise self.error(f"{key}={raw!r} is not an integer; write {key}={default}") from None
        if not lo <= value <= hi:
            raise self.error(f"{key}={value} is out of range; write {lo} to {hi}")
        return value


def parse_send_spec(text: str) -> SendSpec:
    """Parse ``scheme://target?key=value``; a spec that is not one, an unknown scheme or option is a SendError."""
    known = "; ".join(SCHEMES.values())
    if "://" not in text:
        raise SendError(f"{text!r} is not a sender spec; write one of {known}")
    try:
        parts = urlsplit(text)
    except ValueError as exc:
        raise SendError(f"{text!r}: {exc}; quote odd characters in the name (%5B for [)") from None
    scheme = parts.scheme.lower()
    if scheme not in SCHEMES:
        raise SendError(f"{text}: cannot send to {scheme!r}; write one of {known}")
    params = dict(parse_qsl(parts.query, keep_blank_values=True))
    for key in params:
        if key not in _PARAMS[scheme]:
            allowed = ", ".join(_PARAMS[scheme])
            raise SendError(f"{text}: unknown option {key!r} for {scheme}://; known: {allowed}")
    return SendSpec(scheme, unquote(parts.netloc + parts.path), params, text)


def host_port(spec: SendSpec, default_port: int) -> tuple[str, int]:
    """The ``(host, port)`` a network spec sends to: ``HOST:PORT``, ``:PORT`` or ``PORT`` (host 127.0.0.1),
    ``[::1]:PORT``, a bare ``HOST`` (the scheme's port); a port outside 1..65535 is a SendError."""
    from devices.base import split_host_port

    host, port_text = split_host_port(spec.target, DEFAULT_HOST)
    if not port_text:
        return host, default_port
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise spec.error(f"{port_text!r} is not a UDP port; write the receiver's port, 1 to 65535")
    return host, int(port_text)


def _needs_rig(spec: SendSpec, model: FaceModel) -> None:
    if not model.has_rig:
        raise spec.error(
            "this face model has no rig (a marker model), so it has no blendshapes to send; use a model fitted "
            "from an ARKit capture (the default), or send the coefficients with osc:// or midi://"
        )


def arkit_matrix(model: FaceModel) -> np.ndarray:
    """The (R, 52) matrix taking the model's rig weights to the 52 ARKit weights (:func:`arkit_from_rig` is
    linear on finite weights: a split shape is the mean of its sides, a missing one 0)."""
    return arkit_from_rig(np.eye(len(model.rig_names)), model.rig_names)


def cc_values(coeffs: np.ndarray, limits: np.ndarray, bits: int = 14) -> np.ndarray:
    """Each coefficient as a MIDI controller value: -limit..+limit sigma onto 0..16383 (14 bits) or 0..127,
    clipped; 0 sigma is the centre (8192, or 64)."""
    top = (1 << bits) - 1
    c = np.asarray(coeffs, dtype=np.float64)
    lim = np.asarray(limits, dtype=np.float64)
    return np.rint((np.clip(c, -lim, lim) + lim) / (2 * lim) * top).astype(np.int64)


# ---- destinations: opened, fed and closed on the sender's thread ---------------------------------------------
class Destination:
    """Where a sender's frames go. :meth:`open` and :meth:`send` raise :class:`DestinationDown`; all run on the
    sender's thread."""

    def open(self) -> None:  # noqa: B027 - most destinations need nothing
        """Open the transport (raise DestinationDown when it is not there)."""

    def send(self, t: float, coeffs: np.ndarray, head: tuple | None) -> None:
        raise NotImplementedError

    def check(self) -> None:  # noqa: B027 - optional
        """Called now and then while idle: raise DestinationDown(reopen=True) when the far end went away."""

    def close(self) -> None:  # noqa: B027
        """Close the transport; must not raise."""


class UdpDestination(Destination):
    """Datagrams to one host and port on a connected, non-blocking UDP socket, so that a closed port shows up as
    ConnectionRefused on a later send instead of vanishing silently."""

    def __init__(self, spec: SendSpec, default_port: int) -> None:
        self.spec = spec
        self.host, self.port = host_port(spec, default_port)
        self._sock: socket.socket | None = None

    def open(self) -> None:
        try:
            infos = socket.getaddrinfo(self.host, self.port, type=socket.SOCK_DGRAM)
        except OSError as exc:
            raise DestinationDown(
                f"{self.spec.text}: cannot find host {self.host!r} ({exc.strerror or exc}); check the name",
                reopen=True,
            ) from None
        family, kind, proto, _, address = infos[0]
        sock = socket.socket(family, kind, proto)
        try:
            sock.connect(address)
        except OSError as exc:
            sock.close()
            raise DestinationDown(f"{self.spec.text}: {exc.strerror or exc}", reopen=True) from None
        sock.setblocking(False)
        self._sock = sock

    def datagram(self, t: float, coeffs: np.ndarray, head: tuple | None) -> bytes:
        raise NotImplementedError

    def send(self, t: float, coeffs: np.ndarray, head: tuple | None) -> None:
        data = self.datagram(t, coeffs, head)
        try:
            self._sock.send(data)
        except BlockingIOError:
            pass  # the socket's buffer is full: this frame is lost, the next one goes
        except ConnectionRefusedError:
            raise DestinationDown(
                f"{self.spec.text}: nothing is listening on UDP {self.host}:{self.port} (connection refused); "
                "start the receiver, frames are dropped until it listens"
            ) from None
        except OSError as exc:
            raise DestinationDown(f"{self.spec.text}: cannot send: {exc.strerror or exc}") from None

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


class VmcDestination(UdpDestination):
    """The VMC protocol: each frame's 52 ARKit blendshapes and its head bone (see :mod:`puppet.export.vmc`)."""

    def __init__(self, spec: SendSpec, model: FaceModel) -> None:
        super().__init__(spec, VMC_PORT)
        _needs_rig(spec, model)
        self.model = model
        self.to_arkit = arkit_matrix(model)
        self.frames = VmcFrames(ARKIT_NAMES, ok=spec.flag("ok", True), time=spec.flag("time", True))

    def datagram(self, t: float, coeffs: np.ndarray, head: tuple | None) -> bytes:
        return self.frames.encode(self.model.rig_weights(coeffs) @ self.to_arkit, t, head)


class OscDestination(UdpDestination):
    """Plain OSC: the coefficients, the ARKit weights when the model has a rig, the head and the time."""

    def __init__(self, spec: SendSpec, model: FaceModel) -> None:
        super().__init__(spec, OSC_PORT)
        prefix = spec.params.get("prefix", OSC_PREFIX)
        if not prefix.startswith("/") or " " in prefix or "#" in prefix:
            raise spec.error(f"prefix={prefix!r} is not an OSC address; write e.g. prefix=/face")
        self.model = model
        self.to_arkit = arkit_matrix(model) if model.has_rig else None
        self.frames = OscFrames(model.k, ARKIT_NAMES if model.has_rig else (), prefix)

    def datagram(self, t: float, coeffs: np.ndarray, head: tuple | None) -> bytes:
        weights = None if self.to_arkit is None else self.model.rig_weights(coeffs) @ self.to_arkit
        return self.frames.encode(coeffs, weights, t, head)


class MidiDestination(Destination):
    """Control changes out of a MIDI port, through python-rtmidi in a MIDI process of its own
    (:mod:`devices.midi_host`: a crash there is a port that went away, not a stopped performance); only the
    controllers whose value changed are sent, and all of them again whenever the port is (re)opened."""

    def __init__(self, spec: SendSpec, model: FaceModel) -> None:
        from devices.base import DeviceError
        from devices.midi import VIRTUAL_PREFIX, api_name, env_api

        self.spec = spec
        self.virtual = spec.target.startswith(VIRTUAL_PREFIX)
        self.query = spec.target[len(VIRTUAL_PREFIX) :] if self.virtual else spec.target
        if not self.query:
            raise spec.error(
                "name the port: midi://virtual:facepuppet (a new port) or midi://PORT (an existing one)"
            )
        self.bits = spec.int_param("bits", 14, 7, 14)
        if self.bits not in (7, 14):
            raise spec.error(f"bits={self.bits}; write bits=14 (CC pairs) or bits=7")
        self.channel = spec.int_param("channel", 1, 1, 16)
        self.first = spec.int_param("cc", 1, 0, 119)
        last = self.first + model.k - 1
        top = 31 if self.bits == 14 else 119
        if last > top:
            why = (
                "a 14-bit pair needs CC n below 32 (its LSB is n + 32)" if self.bits == 14 else "CC 120+ are modes"
            )
            fit = max(0, top - model.k + 1)
            reach = f"{model.k} components from cc={self.first} reach CC {last}"
            raise spec.error(f"{reach}; {why}: write cc={fit} or less")
        try:
            raw = spec.params.get("api")
            self.requested_api = api_name(raw) if raw else env_api()
        except DeviceError as exc:
            raise spec.error(str(exc)) from None
        self.limits = np.asarray(model.limits, dtype=np.float64)
        self.api: str | None = None
        self.port_name: str | None = None
        self._host = None
        self._last: np.ndarray | None = None
        self._next_check = 0.0

    def _apis(self) -> list[str]:
        from devices.midi import compiled_apis

        return [self.requested_api] if self.requested_api else compiled_apis()

    def open(self) -> None:
        from devices.base import DeviceError, match_name
        from devices.midi import API_LABELS, VIRTUAL_CLIENT
        from devices.midi_host import HostError, HostGone, MidiHost

        self.close()
        problems: list[str] = []
        listed: list[str] = []
        for api in self._apis():
            if self.virtual and api == "winmm":
                problems.append("WinMM has no virtual ports (use loopMIDI and midi://PORT)")
                continue
            host = None
            try:
                host = MidiHost()
                if self.virtual:
                    host.call("open_out", api=api, client=VIRTUAL_CLIENT, virtual=self.query)
                    name = f"{VIRTUAL_CLIENT}:{self.query}"
                else:
                    names = list(host.call("ports", api=api, kind="out"))
                    if not any(self.query.lower() in n.lower() for n in names):
                        listed += [f"{n!r} ({api})" for n in names]
                        host.close()
                        continue
                    name = match_name(self.query, names, "MIDI output port")
                    host.call("open_out", api=api, client=VIRTUAL_CLIENT, port=name, label="out")
            except (HostError, HostGone, OSError) as exc:
                if host is not None:
                    host.kill()
                problems.append(f"{API_LABELS[api]}: {exc}")
                continue
            except DeviceError as exc:  # several ports match
                host.close()
                raise DestinationDown(f"{self.spec.text}: {exc}", reopen=True) from None
            self._host, self.api, self.port_name = host, api, name
            self._last = None
            self._next_check = time.monotonic() + RETRY_S
            return
        more = f" ({'; '.join(problems)})" if problems else ""
        if self.virtual:
            raise DestinationDown(f"{self.spec.text}: cannot open a virtual MIDI output{more}", reopen=True)
        available = ", ".join(listed) or "none"
        raise DestinationDown(
            f"{self.spec.text}: no MIDI port matches {self.query!r}{more}; available: {available}; "
            "start the program that has it, or write midi://virtual:NAME",
            reopen=True,
        )

    def send(self, t: float, coeffs: np.ndarray, head: tuple | None) -> None:
        from devices.midi_host import HostGone

        values = cc_values(coeffs, self.limits, self.bits)
        last = self._last
        status = 0xB0 | (self.channel - 1)
        out: list[list[int]] = []
        for i, v in enumerate(values.tolist()):
            if last is not None and last[i] == v:
                continue
            n = self.first + i
            if self.bits == 14:
                out += [[status, n, v >> 7], [status, n + 32, v & 127]]
            else:
                out.append([status, n, v])
        if out:
            try:
                self._host.notify("send", messages=out)
            except HostGone as exc:
                raise DestinationDown(f"{self.spec.text}: {exc}", reopen=True) from None
        self._last = values

    def check(self) -> None:
        from devices.midi_host import HostError, HostGone

        if self._host is None or time.monotonic() < self._next_check:
            return
        self._next_check = time.monotonic() + RETRY_S
        if not self._host.alive():
            raise DestinationDown(f"{self.spec.text}: the MIDI process stopped", reopen=True)
        if self.virtual:
            return
        try:
            names = list(self._host.call("ports", api=self.api, kind="out"))
        except (HostError, HostGone):  # a broken client: the port is as good as gone
            names = []
        if self.port_name not in names:
            raise DestinationDown(f"{self.spec.text}: MIDI port {self.port_name!r} went away", reopen=True)

    def close(self) -> None:
        host, self._host = self._host, None
        if host is not None:
            host.close()


DESTINATIONS = {"vmc": VmcDestination, "osc": OscDestination, "midi": MidiDestination}


def make_destination(spec: str | SendSpec, model: FaceModel) -> Destination:
    """The destination a spec names, checked but not yet opened (a bad spec is a SendError now)."""
    if isinstance(spec, str):
        spec = parse_send_spec(spec)
    return DESTINATIONS[spec.scheme](spec, model)


# ---- the sender: a queue and a thread --------------------------------------------------------------------------
class Sender:
    """One destination fed from its own named daemon thread. :meth:`send` only queues the frame.

    ``status``: ``"connecting"``, ``"sending"``, ``"down"`` (frames fail; :attr:`error` says why) or ``"closed"``.
    ``sent`` counts frames that went out, ``failed`` those that could not, ``dropped`` those the full queue
    pushed out before they were sent.
    """

    def __init__(
        self,
        spec: str | SendSpec,
        model: FaceModel,
        queue_frames: int = QUEUE_FRAMES,
        destination: Destination | None = None,
    ) -> None:
        self.spec = parse_send_spec(spec) if isinstance(spec, str) else spec
        self.destination = destination if destination is not None else make_destination(self.spec, model)
        self.status = "connecting"
        self.error: str | None = None
        self.sent = self.failed = self.dropped = 0
        self._reported = False
        self._queue: deque = deque(maxlen=max(1, int(queue_frames)))
        self._lock = threading.Lock()
        self._bell: queue.SimpleQueue = queue.SimpleQueue()  # wakes the thread: 4 us where a Condition takes 20+
        self._idle = False  # the thread is about to wait for the bell
        self._pending = 0
        self._closing = False
        self._thread = threading.Thread(target=self._run, name=f"facepuppet-send-{self.spec.text}", daemon=True)
        self._thread.start()

    @property
    def text(self) -> str:
        return self.spec.text

    def send(self, t: float, coeffs: np.ndarray, head: Sequence[float] | None = None) -> None:
        """Queue one frame: time ``t`` (seconds), ``coeffs`` (k,) in sigma, ``head`` (yaw, pitch, roll) radians or
        None. Returns at once; when the queue is full the oldest frame is dropped."""
        frame = (float(t), np.array(coeffs, dtype=np.float64), None if head is None else tuple(map(float, head)))
        with self._lock:
            if self._closing:
                return
            if len(self._queue) == self._queue.maxlen:
                self.dropped += 1
                self._pending -= 1
            self._queue.append(frame)
            self._pending += 1
        if self._idle:  # read after the append: a thread that has not yet gone idle sees the frame itself
            self._idle = False
            self._bell.put(None)

    def new_error(self) -> str | None:
        """The destination's error the first time it is asked for (once per time it goes down), else None."""
        err = self.error
        if err is None or self._reported:
            return None
        self._reported = True
        return err

    def flush(self, timeout: float = 1.0) -> bool:
        """Wait until every queued frame has been sent or failed; False when ``timeout`` ran out first."""
        deadline = time.monotonic() + timeout
        while self._pending > 0:
            if time.monotonic() >= deadline or not self._thread.is_alive():
                return False
            time.sleep(0.001)
        return True

    def close(self, timeout: float = 1.0) -> None:
        """Send what is queued (up to ``timeout``), stop the thread, close the destination; safe to call twice."""
        with self._lock:
            self._closing = True
        self._bell.put(None)
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)
        self.status = "closed"

    def summary(self) -> str:
        """One line: ``vmc://127.0.0.1:39539: 180 frames sent`` (with failed and dropped ones when there were)."""
        text = f"{self.text}: {self.sent} frames sent"
        if self.failed:
            text += f", {self.failed} failed"
        if self.dropped:
            text += f", {self.dropped} dropped (the sender fell behind)"
        return text

    def _down(self, message: str) -> None:
        if self.status != "down":  # a new time down: its error is handed out once more
            self._reported = False
        self.error, self.status = message, "down"

    def _run(self) -> None:
        dest = self.destination
        opened = False
        next_open = 0.0
        last_fail = -1e9

        def fail(exc: Exception, frame) -> bool:
            """Count and report a failure; True when the destination must be opened again."""
            nonlocal last_fail
            if frame is not None:
                self.failed += 1
            last_fail = time.monotonic()
            if isinstance(exc, DestinationDown):
                self._down(str(exc))
                return exc.reopen
            self._down(f"{self.text}: {type(exc).__name__}: {exc}")  # a bug must not kill the thread silently
            return False

        while True:
            now = time.monotonic()
            if not opened and now >= next_open:  # open at once, so that a virtual MIDI port is there to connect
                next_open = now + RETRY_S
                try:
                    dest.open()
                    opened = True
                    if self.status == "connecting":
                        self.status = "sending"
                except Exception as exc:  # noqa: BLE001 - DestinationDown, or a bug: reported, tried again
                    fail(exc, None)
            frame = self._next_frame(0.5 if opened else min(0.5, max(0.01, next_open - time.monotonic())))
            if frame is None and self._closing and not self._queue:
                break
            try:
                if not opened:
                    if frame is not None:
                        self.failed += 1
                elif frame is None:
                    dest.check()
                else:
                    dest.check()  # rate-limited by the destination: a MIDI port that went away
                    dest.send(*frame)
                    self.sent += 1
                    if self.status == "down" and time.monotonic() - last_fail >= RECOVER_S:
                        self.status, self.error = "sending", None
            except Exception as exc:  # noqa: BLE001 - DestinationDown, or a bug
                if fail(exc, frame) and opened:
                    dest.close()
                    opened = False
            finally:
                if frame is not None:
                    with self._lock:
                        self._pending -= 1
        dest.close()
        with self._lock:
            self._pending = 0

    def _next_frame(self, timeout: float):
        """The oldest queued frame, waiting for one up to ``timeout`` seconds (None: none came, or closing)."""
        with self._lock:
            if self._queue:
                return self._queue.popleft()
            if self._closing:
                return None
        self._idle = True  # set before looking again, so that a send after this rings the bell
        with self._lock:
            if self._queue or self._closing:
                self._idle = False
                return self._queue.popleft() if self._queue else None
        with contextlib.suppress(queue.Empty):
            self._bell.get(timeout=timeout)
        self._idle = False
        with self._lock:
            return self._queue.popleft() if self._queue else None


class Senders:
    """Several senders fed the same frames (``--send`` repeated); empty, every call does nothing."""

    def __init__(self, senders: Iterable[Sender] = ()) -> None:
        self.senders = list(senders)

    def __iter__(self) -> Iterator[Sender]:
        return iter(self.senders)

    def __len__(self) -> int:
        return len(self.senders)

    def send(self, t: float, coeffs: np.ndarray, head: Sequence[float] | None = None) -> None:
        """Queue one frame on every sender (see :meth:`Sender.send`)."""
        for s in self.senders:
            s.send(t, coeffs, head)

    @property
    def errors(self) -> list[str]:
        """The error of every sender that is down now."""
        return [s.error for s in self.senders if s.error is not None]

    def new_errors(self) -> list[str]:
        """Errors not handed out before (each once per time its sender goes down)."""
        return [e for e in (s.new_error() for s in self.senders) if e is not None]

    def flush(self, timeout: float = 1.0) -> bool:
        """Wait until every sender has sent what was queued (see :meth:`Sender.flush`)."""
        deadline = time.monotonic() + timeout
        return all(s.flush(max(0.0, deadline - time.monotonic())) for s in self.senders)

    def close(self, timeout: float = 1.0) -> None:
        """Close every sender (each sends what it has queued first)."""
        for s in self.senders:
            s.close(timeout)

    def summary(self) -> list[str]:
        """One line a sender (see :meth:`Sender.summary`)."""
        return [s.summary() for s in self.senders]


def open_senders(specs: Iterable[str], model: FaceModel) -> Senders:
    """Senders for every spec, all checked before any starts (a bad spec is a SendError naming it)."""
    parsed = [parse_send_spec(s) for s in specs or ()]
    destinations = [make_destination(spec, model) for spec in parsed]  # every spec checked before a thread starts
    return Senders(Sender(spec, model, destination=d) for spec, d in zip(parsed, destinations, strict=True))


__all__ = [
    "DEFAULT_HOST",
    "OSC_PORT",
    "SCHEMES",
    "VMC_PORT",
    "DestinationDown",
    "SendError",
    "SendSpec",
    "Sender",
    "Senders",
    "arkit_matrix",
    "cc_values",
    "host_port",
    "make_destination",
    "open_senders",
    "parse_send_spec",
]
