"""MIDI in a process of its own: python-rtmidi's clients live in a child process that this module is the
program of, and the parent talks to it through two pipes.

Why: rtmidi's JACK input and output threads have crashed the whole process under load (a heap write in
``jackProcessIn``, a segfault while a port closed), with either of python-rtmidi's reading modes. A crash of the
child is only a MIDI disconnect to the parent: its device reports it and reconnects with a fresh child, and the
take, the engine and the window go on. A JACK server that stopped needs no care either: the child is killed,
never asked to close clients that libjack may have freed.

The parent side is :class:`MidiHost`: ``call(op, ...)`` runs one command and returns its result (or raises
:class:`HostError` with the child's one-line reason), ``messages(timeout)`` returns what an opened input got, and
``notify(op, ...)`` sends a command without waiting (output at frame rate). Lines are JSON both ways. Commands:

``ports(api, kind)``
    The port names of ``kind`` ``"in"`` or ``"out"`` through ``api`` (``"jack"``, ...).
``open_in(api, client, port | virtual, [label])``
    Open an input client named ``client`` on the port called ``port`` (connecting its own port ``label`` to
    it), or a virtual input called ``virtual``; its messages then stream to the parent as
    ``{"ev": "m", "b": [[t, bytes], ...]}``, ``t`` on ``time.monotonic`` (one clock for every process on the
    machine), rebuilt from rtmidi's deltas by :class:`~devices.midi_parse.ArrivalClock`. When the port leaves
    the port list the child says ``{"ev": "gone", "why": ...}``.
``open_out(api, client, port | virtual, [label])``
    Open an output, the same way.
``send(messages, [gap], [every])``
    Send each message (a list of bytes), sleeping ``gap`` seconds after each ``every`` of them; the monotonic
    time of each send.
``quit``
    Close every client and exit.

The child stops on its own when its stdin closes (the parent went away, even by SIGKILL).
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence

from devices.base import DeviceError

READ_SLEEP_S = 0.0005
"""How long the child's reader sleeps when rtmidi's queue is empty."""
QUEUE_SIZE = 65536
"""Messages rtmidi's queue holds for the child's reader (a minute of a saturated 31.25 kbaud DIN cable)."""
BATCH = 1024
"""At most this many messages go to the parent in one line."""
CALL_TIMEOUT_S = 10.0
"""How long a command may take before the child counts as hung (opening a JACK client takes milliseconds)."""
APIS: dict[str, str] = {
    "alsa": "LINUX_ALSA",
    "jack": "UNIX_JACK",
    "coremidi": "MACOSX_CORE",
    "winmm": "WINDOWS_MM",
}
"""The ``api=`` names and the rtmidi API each means (``API_UNIX_JACK`` ...)."""


WRAPPER_ENV, LOG_ENV = "FACEPUPPET_MIDI_HOST_WRAPPER", "FACEPUPPET_MIDI_HOST_LOG"
"""For taking a crash of the child apart: a command line the child runs under (``gdb -batch -ex run -ex bt
--args``), and a file its stderr is appended to (with a Python traceback of every thread when it crashes)."""


def _debug_log():
    path = os.environ.get(LOG_ENV)
    return open(path, "ab") if path else None  # noqa: SIM115 - the child's stderr, for its life


_PACKAGE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class HostError(DeviceError):
    """A command the child could not do (no such port, the MIDI API is not there): the child's reason."""


class HostGone(Exception):
    """The child is not there any more (it exited, crashed or hung): everything it held is gone."""


class PortGone(Exception):
    """The input port the child read left the port list."""


# ---- the parent's side ---------------------------------------------------------------------------------------
class MidiHost:
    """A child process that holds rtmidi clients (see the module's docstring); use from one thread at a time."""

    def __init__(self, env: dict[str, str] | None = None) -> None:
        self.born = time.monotonic()
        log = _debug_log()
        self._proc = subprocess.Popen(
            [*shlex.split(os.environ.get(WRAPPER_ENV, "")), sys.executable, "-m", "devices.midi_host"],
            cwd=_PACKAGE_ROOT,  # -m looks in the working folder first: this package's, not a user's "devices"
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=log or subprocess.DEVNULL,  # ALSA and JACK print to fd 2 when a server is missing
            env=env,
            start_new_session=True,  # Ctrl+C in a terminal is the parent's to handle, not a dead MIDI port
            close_fds=True,
        )
        if log is not None:
            log.close()  # the child has its own copy
        self._fd = self._proc.stdout.fileno()
        self._buf = b""
        self._lines: list[dict] = []
        self._pending: list[list] = []
        self._gone: str | None = None
        self._ids = 0
        self._lock = threading.RLock()

    @property
    def pid(self) -> int:
        return self._proc.pid

    def alive(self) -> bool:
        """Whether the child still runs and has not been given up on."""
        return self._gone is None and self._proc.poll() is None

    # ---- talking ---------------------------------------------------------------------------------------------
    def _write(self, obj: dict) -> None:
        try:
            self._proc.stdin.write(json.dumps(obj, separators=(",", ":")).encode() + b"\n")
            self._proc.stdin.flush()
        except (BrokenPipeError, OSError, ValueError):
            raise self._dead() from None

    def _dead(self) -> HostGone:
        if self._gone is None:
            code = self._proc.poll()
            if code is None:
                self._gone = "the MIDI process stopped answering"
            elif code < 0:
                try:
                    sig = signal.Signals(-code).name
                except ValueError:
                    sig = f"signal {-code}"
                self._gone = f"the MIDI process crashed ({sig})"
            else:
                self._gone = f"the MIDI process exited (code {code})"
            self.kill()
        return HostGone(self._gone)

    def _fill(self, timeout: float) -> bool:
        """Read what the child wrote within ``timeout`` seconds into whole lines; False when nothing came."""
        if self._gone is not None:
            raise HostGone(self._gone)
        try:
            ready, _, _ = select.select([self._fd], [], [], max(0.0, timeout))
        except (OSError, ValueError):
            raise self._dead() from None
        if not ready:
            return False
        try:
            chunk = os.read(self._fd, 1 << 16)
        except OSError:
            chunk = b""
        if not chunk:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._proc.wait(1.0)
            raise self._dead()
        *whole, self._buf = (self._buf + chunk).split(b"\n")
        for line in whole:
            if not line:
                continue
            try:
                obj = json.loads(line)
            except ValueError:
                continue
            if obj.get("ev") == "m":
                self._pending.extend(obj["b"])
            else:
                self._lines.append(obj)
        return True

    def call(self, op: str, timeout: float = CALL_TIMEOUT_S, **args: object):
        """Run command ``op`` in the child and return its result; HostError with the child's reason when it
        could not, HostGone when the child is not there or does not answer within ``timeout`` seconds."""
        with self._lock:
            self._ids += 1
            ident = self._ids
            self._write({"op": op, "id": ident, **args})
            deadline = time.monotonic() + timeout
            while True:
                for i, obj in enumerate(self._lines):
                    if obj.get("id") == ident:
                        del self._lines[i]
                        if "error" in obj:
                            raise HostError(obj["error"])
                        return obj.get("ok")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise self._dead()
                self._fill(left)

    def notify(self, op: str, **args: object) -> None:
        """Send command ``op`` without waiting for it (the child answers nothing); HostGone when it is gone."""
        with self._lock:
            self._write({"op": op, **args})
            while self._fill(0.0):  # keep the child's pipe drained of anything it said
                pass
            self._lines = [o for o in self._lines if "id" not in o]

    def messages(self, timeout: float) -> list[list]:
        """The ``[t, bytes]`` of every message the opened input got, waiting up to ``timeout`` seconds for one;
        PortGone when the child saw its port go, HostGone when the child went."""
        with self._lock:
            if not self._pending and not self._gone_event():
                try:
                    self._fill(timeout)
                    while self._fill(0.0):
                        pass
                except HostGone:
                    if not self._pending:
                        raise
                    # what came before the child went is handed on; the next call says it went
            out, self._pending = self._pending, []
            if not out:
                why = self._gone_event()
                if why is not None:
                    raise PortGone(why)
            return out

    def _gone_event(self) -> str | None:
        for obj in self._lines:
            if obj.get("ev") == "gone":
                return obj.get("why") or "the MIDI port went away"
        return None

    # ---- ending --------------------------------------------------------------------------------------------
    def close(self, timeout: float = 5.0) -> None:
        """Ask the child to close its clients and exit; kill it when it does not within ``timeout`` seconds."""
        if self._proc.poll() is None and self._gone is None:
            with contextlib.suppress(HostGone, HostError):
                self.call("quit", timeout=timeout)
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._proc.wait(timeout)
        self.kill()

    def kill(self) -> None:
        """End the child now, closing nothing (for a JACK server that stopped: its clients must not be closed)."""
        if self._gone is None:
            self._gone = "the MIDI process was closed"
        if self._proc.poll() is None:
            with contextlib.suppress(OSError):
                self._proc.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._proc.wait(2.0)
        for pipe in (self._proc.stdin, self._proc.stdout):
            with contextlib.suppress(OSError):
                pipe.close()


# ---- the child -----------------------------------------------------------------------------------------------
class _Child:
    """The child's state: the probes that list ports, one input or output client, and the input's reader."""

    def __init__(self, rtmidi) -> None:
        self.rtmidi = rtmidi
        self.out_lock = threading.Lock()
        self.probes: dict[tuple[str, str], object] = {}
        self.input = None
        self.output = None
        self.stop = threading.Event()
        self.reader: threading.Thread | None = None

    def emit(self, obj: dict) -> None:
        data = json.dumps(obj, separators=(",", ":")).encode() + b"\n"
        with self.out_lock:
            try:
                sys.stdout.buffer.write(data)
                sys.stdout.buffer.flush()
            except (BrokenPipeError, OSError, ValueError):
                os._exit(0)  # the parent went away

    def api(self, name: str) -> int:
        if name not in APIS or not hasattr(self.rtmidi, f"API_{APIS[name]}"):
            raise HostError(f"this python-rtmidi has no MIDI API {name!r}")
        return getattr(self.rtmidi, f"API_{APIS[name]}")

    def probe(self, api: str, kind: str):
        key = (api, kind)
        if key not in self.probes:
            cls = self.rtmidi.MidiIn if kind == "in" else self.rtmidi.MidiOut
            self.probes[key] = cls(self.api(api), name="facepuppet-probe")
        return self.probes[key]

    def drop_probes(self, api: str) -> None:
        for key in [k for k in self.probes if k[0] == api]:
            client = self.probes.pop(key)
            with contextlib.suppress(Exception):
                client.delete()

    # ---- commands ------------------------------------------------------------------------------------------
    def ports(self, api: str, kind: str = "in") -> list[str]:
        return list(self.probe(api, kind).get_ports())

    def _open(self, client, port: str | None, virtual: str | None, label: str | None) -> str:
        if virtual is not None:
            client.open_virtual_port(virtual)
            return virtual
        names = list(client.get_ports())
        if port not in names:
            raise HostError(f"MIDI port {port!r} went away")
        client.open_port(names.index(port), label or "port")
        return port

    def open_in(
        self,
        api: str,
        client: str,
        port: str | None = None,
        virtual: str | None = None,
        label: str | None = None,
        poll: float = 0.1,
    ) -> str:
        if self.input is not None:
            raise HostError("an input is open already")
        rt = self.rtmidi.MidiIn(self.api(api), name=client, queue_size_limit=QUEUE_SIZE)
        rt.ignore_types(sysex=True, timing=True, active_sense=True)
        name = self._open(rt, port, virtual, label)
        self.input = rt
        self.drop_probes(api)  # the reading client lists the ports now: one client in JACK's graph, not two
        watch = None if virtual is not None else port
        self.reader = threading.Thread(
            target=self._read_or_say, args=(rt, watch, poll), name="facepuppet-midi-host-reader", daemon=True
        )
        self.reader.start()
        return name

    def open_out(
        self, api: str, client: str, port: str | None = None, virtual: str | None = None, label: str | None = None
    ) -> str:
        if self.output is not None:
            raise HostError("an output is open already")
        rt = self.rtmidi.MidiOut(self.api(api), name=client)
        name = self._open(rt, port, virtual, label)
        self.output = rt
        return name

    def send(self, messages: Sequence[Sequence[int]], gap: float = 0.0, every: int = 1) -> list[float]:
        if self.output is None:
            raise HostError("no output is open")
        times = []
        for i, m in enumerate(messages, 1):
            times.append(time.monotonic())
            self.output.send_message(list(m))
            if gap and i % every == 0:
                time.sleep(gap)
        return times

    def quit(self) -> None:
        self.stop.set()
        if self.reader is not None:
            self.reader.join(1.0)
        for client in [self.input, self.output, *self.probes.values()]:
            if client is None:
                continue
            with contextlib.suppress(Exception):
                client.close_port()
            with contextlib.suppress(Exception):
                client.delete()

    # ---- the input's reader ----------------------------------------------------------------------------------
    def _read_or_say(self, rt, watch: str | None, poll: float) -> None:
        """The reader; a failure in it is the port gone (the parent reconnects), with the reason."""
        try:
            self._read(rt, watch, poll)
        except Exception as exc:  # noqa: BLE001 - said to the parent, not lost in a dead thread
            self.emit({"ev": "gone", "why": f"the MIDI reader failed: {type(exc).__name__}: {exc}"})

    def _read(self, rt, watch: str | None, poll: float) -> None:
        from devices.midi_parse import ArrivalClock

        stamps = ArrivalClock()
        batch: list[list] = []
        next_check = time.monotonic() + poll
        while not self.stop.is_set():
            got = rt.get_message()
            if got is not None:
                data, delta = got
                batch.append([stamps.stamp(delta, time.monotonic()), data])
                if len(batch) >= BATCH:
                    self.emit({"ev": "m", "b": batch})
                    batch = []
                continue
            if batch:
                self.emit({"ev": "m", "b": batch})
                batch = []
                next_check = time.monotonic() + poll
                continue
            now = time.monotonic()
            if watch is not None and now >= next_check:
                try:
                    listed = watch in rt.get_ports()
                except Exception as exc:  # noqa: BLE001 - rtmidi's errors are not one class
                    self.emit({"ev": "gone", "why": f"could not list MIDI ports: {exc}"})
                    return
                if not listed:
                    self.emit({"ev": "gone", "why": f"MIDI port {watch!r} went away"})
                    return
                next_check = time.monotonic() + poll
            time.sleep(READ_SLEEP_S)


def main() -> None:
    """The child's loop: one command a line on stdin, one answer a line on stdout, until stdin closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if os.environ.get(LOG_ENV):
        import faulthandler

        faulthandler.enable(all_threads=True)
    import rtmidi

    child = _Child(rtmidi)
    commands = {"ports": child.ports, "open_in": child.open_in, "open_out": child.open_out, "send": child.send}
    for line in sys.stdin.buffer:
        try:
            cmd = json.loads(line)
        except ValueError:
            continue
        op, ident = cmd.pop("op", None), cmd.pop("id", None)
        if op == "quit":
            child.quit()
            if ident is not None:
                child.emit({"id": ident, "ok": None})
            os._exit(0)
        try:
            if op not in commands:
                raise HostError(f"no command {op!r}")
            result = commands[op](**cmd)
        except Exception as exc:  # noqa: BLE001 - every failure is the parent's one-line reason
            if ident is not None:
                child.emit({"id": ident, "error": str(exc) or type(exc).__name__})
            continue
        if ident is not None:
            child.emit({"id": ident, "ok": result})
    os._exit(0)  # stdin closed: the parent went; skip rtmidi's destructors (a stopped JACK frees its clients)


if __name__ == "__main__":
    main()
