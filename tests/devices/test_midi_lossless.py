"""Lossless MIDI input beside a busy interpreter, a sender's port unplugged and replugged, and a JACK server that
is killed and started again: facepuppet's MIDI driver on real JACK servers (dummy driver).

The loss test and the server-death tests run JACK servers of their own (the module's shared one, from
test_midi_jack, must stay up), realtime (``-R``) where the system allows it. A JACK client that is not scheduled
in time for a period (an xrun) loses that period's MIDI, whoever it is: the sender's C++ callback as much as the
driver's. That is JACK's scheduling, not what is tested, and on a loaded two-core virtual machine it happens
even to realtime clients at 64 frames (1.3 ms): one run in eight lost one period's messages. So the loss test's
server has 1024-frame periods (21 ms), where no xrun was seen in realtime. What is tested is that no Python runs
in JACK's thread: the driver that read through mido's callback lost or repeated 46 to 125 of these 10,000
messages under this load on that server (about 7900 at 64 frames).

Sends are paced: 20 messages every 2 ms (10,000 a second, ten times a saturated MIDI cable). Bursts of 60 or
more within one 64-frame period are lost or repeated on the sending side (measured here; rtmidi's JACK output),
40 were safe; 1024-frame periods took 40 every 2 ms (about 400 a period) without a loss.
"""

from __future__ import annotations

import itertools
import os
import shutil
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

import devices
from devices import STATUS, EventQueue
from devices.midi_parse import ArrivalClock
from tests.devices.test_midi_jack import (
    cc,
    collect,
    exchange,
    jack,  # noqa: F401 - the shared JACK server fixture (the port test uses it)
    wait_status,
)
from tests.jack import Sender

rtmidi = pytest.importorskip("rtmidi")
midi = pytest.importorskip("devices.midi")

COUNT = 10_000
BATCH, GAP = 20, 0.002
"""Messages sent back to back, and the pause after each batch."""
CONTROLLERS = [n for n in range(120) if n not in (6, 38, 96, 97, 98, 99, 100, 101)]
"""The controllers that carry the sequence numbers: not data entry, increment or (N)RPN selection."""

_ids = itertools.count()


def seq_message(i: int) -> list[int]:
    """Message ``i`` of the sequence: controller and value are its number (128 values a controller)."""
    return cc(CONTROLLERS[i // 128], i % 128)


def seq_key(i: int) -> tuple[str, float]:
    return f"cc{CONTROLLERS[i // 128]}", (i % 128) / 127


# ---- the arrival times (no server) --------------------------------------------------------------------------
def test_arrival_clock_rebuilds_arrivals_from_deltas_never_after_the_take():
    c = ArrivalClock()
    # two messages 1 ms apart (rtmidi's deltas), both taken off the queue at 10.008 (the GIL came late)
    assert c.stamp(0.0, 10.008) == pytest.approx(10.008)  # nothing better is known yet
    assert c.stamp(0.001, 10.008) == pytest.approx(10.008)  # never after its own take (10.009 would be)
    # one 17 ms later, taken at once, pins the offset: it is stamped at its take ...
    assert c.stamp(0.017, 10.0202) == pytest.approx(10.0202)
    # ... and one 10 ms after it but taken 10.8 ms late keeps its arrival, 10 ms after the previous one
    assert c.stamp(0.010, 10.041) == pytest.approx(10.0302, abs=1e-5)
    # a stamp never goes back, not even on a clock that does
    before = c.stamp(0.0, 10.050)
    assert c.stamp(0.0, 9.0) == before
    c.reset()
    assert c.stamp(0.0, 3.0) == 3.0


# ---- a JACK server of a test's own --------------------------------------------------------------------------
class OwnJack:
    """A private JACK server (dummy driver, ``period`` frames at 48 kHz) that a test may kill and start again
    under the same name (which also frees its slot in JACK's registry of servers); realtime where the system
    allows it."""

    def __init__(self, log_dir, period: int = 64):
        self.name = f"fp-lossless-{os.getpid()}-{next(_ids)}"
        self.period = period
        self.log_path = log_dir / f"{self.name}.log"
        self.proc: subprocess.Popen | None = None
        self.realtime = True
        self._logs: list[str] = []

    def start(self) -> OwnJack:
        mode = ["-R", "-P", "70"] if self.realtime else ["-r"]
        with open(self.log_path, "w") as log:
            self.proc = subprocess.Popen(
                ["jackd", "-n", self.name, *mode, "-d", "dummy", "-r", "48000", "-p", str(self.period)],
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        env = dict(os.environ, JACK_DEFAULT_SERVER=self.name)
        ready = subprocess.run(
            ["jack_wait", "-w", "-t", "10"], capture_output=True, text=True, env=env, timeout=20
        )
        if ready.returncode != 0 or self.proc.poll() is not None:
            self.stop()
            pytest.skip(f"jackd did not start: {self.log()[-1500:]}")
        if self.realtime and "Cannot use real-time scheduling" in self.log():
            self.stop()
            self.realtime = False
            return self.start()
        return self

    @property
    def period_s(self) -> float:
        return self.period / 48000

    def log(self) -> str:
        return "".join(self._logs) + (self.log_path.read_text(errors="replace") if self.log_path.exists() else "")

    def xruns(self) -> int:
        return self.log().count("JackEngine::XRun")

    def kill(self, sig: int = signal.SIGKILL) -> None:
        self.proc.send_signal(sig)
        self.proc.wait(10)
        self._logs.append(self.log_path.read_text(errors="replace"))
        self.proc = None

    def stop(self) -> None:
        if self.proc is not None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
            self.proc = None


@pytest.fixture
def own_jack(tmp_path, monkeypatch):
    """Start a private server for this test (every JACK client of the process uses it meanwhile)."""
    if shutil.which("jackd") is None or shutil.which("jack_wait") is None:
        pytest.skip("jackd is not installed (apt-get install jackd2)")
    if "jack" not in midi.compiled_apis():
        pytest.skip("python-rtmidi was built without JACK")
    made: list[OwnJack] = []

    def make(period: int = 64) -> OwnJack:
        server = OwnJack(tmp_path, period)
        made.append(server)
        monkeypatch.setenv("JACK_DEFAULT_SERVER", server.name)
        return server.start()

    yield make
    for server in made:
        server.stop()


# ---- (a) no message lost beside a busy interpreter ----------------------------------------------------------
class Load:
    """What a frame loop puts beside the driver: an engine thread at 240 Hz that drains the events and does a
    millisecond of Python a step, a render thread of numpy work, and a pure-Python busy loop."""

    def __init__(self, events: EventQueue):
        self.events = events
        self.got: list[tuple[float, object]] = []  # (drain time, event)
        self.steps = self.spins = self.renders = 0
        self.stop = threading.Event()
        self.threads = [threading.Thread(target=f, daemon=True) for f in (self.engine, self.render, self.spin)]

    def __enter__(self) -> Load:
        for t in self.threads:
            t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        for t in self.threads:
            t.join(5)

    def engine(self) -> None:
        next_t, acc = time.monotonic(), 0.0
        while not self.stop.is_set():
            now = time.monotonic()
            self.got.extend((now, e) for e in self.events.drain())
            for i in range(3000):
                acc += i * 0.5
            self.steps += 1
            next_t += 1 / 240
            left = next_t - time.monotonic()
            if left > 0:
                time.sleep(left)
            else:
                next_t = time.monotonic()

    def render(self) -> None:
        a = np.random.default_rng(0).random(1_000_000)
        b = np.empty_like(a)
        while not self.stop.is_set():
            np.sin(a, out=b)
            np.multiply(b, a, out=b)
            self.renders += 1

    def spin(self) -> None:
        x = 0
        while not self.stop.is_set():
            for i in range(10_000):
                x += i
            self.spins += 1


@pytest.mark.system
def test_ten_thousand_paced_ccs_beside_a_busy_interpreter_all_arrive_in_order(own_jack):
    server = own_jack(period=1024)
    s = Sender(f"fp-seq-{os.getpid()}")
    events = EventQueue()
    dev = devices.open_device(f"midi://{s.name}?api=jack&profile=none", events)
    try:
        assert dev.status == "open"
        time.sleep(0.05)
        events.drain()
        with Load(events) as load:
            start = time.monotonic()
            sent = s.send_paced([seq_message(i) for i in range(COUNT)], every=BATCH, gap=GAP)
            send_s = time.monotonic() - start
            deadline = time.monotonic() + 5.0
            while sum(e.control != STATUS for _, e in load.got) < COUNT and time.monotonic() < deadline:
                time.sleep(0.05)
        rate = load.steps / (time.monotonic() - start)
        load.got.extend((time.monotonic(), e) for e in events.drain())  # any the engine had not taken yet
    finally:
        dev.close()
        s.close()
    got = [(t, e) for t, e in load.got if e.control != STATUS]
    keys = [(e.control, e.value) for _, e in got]
    expected = [seq_key(i) for i in range(COUNT)]
    if keys != expected:
        index = {k: i for i, k in enumerate(expected)}
        seen = [index.get(k, -1) for k in keys]
        first = next((j for j, (a, b) in enumerate(zip(keys, expected, strict=False)) if a != b), len(keys))
        pytest.fail(
            f"sent {COUNT} in {send_s:.1f} s ({'realtime' if server.realtime else 'non-realtime'} JACK, "
            f"{server.xruns()} xruns): got {len(keys)}, {COUNT - len(set(keys))} lost, "
            f"{len(keys) - len(set(keys))} repeated, first difference at {first}, "
            f"in order: {all(b > a for a, b in zip(seen, seen[1:], strict=False))}"
        )
    # the load was there: the engine stepped, the busy loop and the render ran all along
    assert load.spins > 50 and load.renders > 5 and rate > 60, (load.spins, load.renders, rate)
    # each stamp is the arrival: not before the send, not after the engine took it, and within about a JACK
    # period of the send (its latency) even when the engine took it much later
    stamped = np.array([e.t for _, e in got])
    drained = np.array([t for t, _ in got])
    sent_t = np.array(sent)
    assert np.all(stamped >= sent_t - 1e-3), float((sent_t - stamped).max())
    assert np.all(stamped <= drained + 1e-9)
    assert np.all(np.diff(stamped) >= 0)
    lag = float(np.median(stamped - sent_t))
    print(
        f"{COUNT} CCs sent in {send_s:.2f} s ({'realtime' if server.realtime else 'non-realtime'} JACK, "
        f"{server.period_s * 1e3:.2f} ms periods, {server.xruns()} xruns), all received in order; engine "
        f"{rate:.0f} steps/s; median send->stamp {lag * 1e3:.2f} ms, send->drained "
        f"{float(np.median(drained - sent_t)) * 1e3:.2f} ms, max {float((drained - sent_t).max()) * 1e3:.1f} ms"
    )
    assert lag < server.period_s + 0.004, (lag, float(np.median(drained - sent_t)), server.period_s)


# ---- (b) a sender's port unplugged and plugged in again -----------------------------------------------------
@pytest.mark.usefixtures("jack")
def test_a_port_removed_and_recreated_disconnects_then_reconnects_each_time():
    client = f"fp-replug-again-{os.getpid()}"
    s = Sender(client)
    events = EventQueue()
    dev = devices.open_device(f"midi://{s.name}?api=jack&profile=none", events)
    try:
        assert wait_status(events, 1.0) is not None
        exchange(s, events, [cc(7, 1)], [("cc7", 1 / 127)])
        for round_ in range(3):
            s.close()  # unplugged: the port is unregistered
            gone = wait_status(events, 0.0, timeout=2.0)
            assert gone is not None and dev.status == "disconnected", round_
            assert "went away" in (dev.error or "")
            s = Sender(client)  # plugged in again: a port of the same name
            back = wait_status(events, 1.0, timeout=3.0)
            assert back is not None and dev.status == "open", (round_, dev.error)
            msgs = [cc(7, 10 + round_), cc(8, 20 + round_)]
            exchange(s, events, msgs, [("cc7", (10 + round_) / 127), ("cc8", (20 + round_) / 127)])
    finally:
        dev.close()
        s.close()


# ---- (c) the JACK server killed and started again -----------------------------------------------------------
def statuses(events: EventQueue, seconds: float) -> list[float]:
    """The status values among the events of the next ``seconds``."""
    return [e.value for e in collect(events, 10_000, timeout=seconds, status=True) if e.control == STATUS]


@pytest.mark.system
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["killed", "terminated"])
def test_a_jack_server_that_stops_is_a_disconnect_and_its_restart_a_reconnect(own_jack, sig):
    server = own_jack()
    pid = os.getpid()
    s = Sender(f"fp-death-{pid}")
    named, virtual = EventQueue(), EventQueue()
    dev = devices.open_device(f"midi://{s.name}?api=jack&profile=none", named)
    vdev = devices.open_device(f"midi://virtual:fp-death-v-{pid}?api=jack", virtual)
    senders = [s]
    try:
        player = Sender(f"fp-death-player-{pid}", connect_to=vdev.port_name)
        senders.append(player)
        assert wait_status(named, 1.0) is not None and wait_status(virtual, 1.0) is not None
        exchange(s, named, [cc(1, 1)], [("cc1", 1 / 127)])
        exchange(player, virtual, [cc(2, 2)], [("cc2", 2 / 127)])

        server.kill(sig)
        for d, q in ((dev, named), (vdev, virtual)):
            assert wait_status(q, 0.0, timeout=2.0) is not None, d.error
            assert d.status == "disconnected" and "JACK server" in (d.error or ""), d.error
        for old in senders:
            old.abandon()
        # down: one disconnect, then quiet (the retries open no client and say nothing new)
        assert statuses(named, 0.8) == [] and statuses(virtual, 0.01) == []
        assert dev.status == vdev.status == "disconnected"

        server.start()  # the same name: a new server
        s2 = Sender(s.client)  # the sender comes back too
        senders.append(s2)
        assert wait_status(named, 1.0, timeout=5.0) is not None, dev.error
        assert wait_status(virtual, 1.0, timeout=5.0) is not None, vdev.error  # its port made again
        player2 = Sender(f"fp-death-player2-{pid}", connect_to=vdev.port_name)
        senders.append(player2)
        time.sleep(0.02)
        exchange(s2, named, [cc(1, 3), cc(1, 4)], [("cc1", 3 / 127), ("cc1", 4 / 127)])
        exchange(player2, virtual, [cc(2, 5)], [("cc2", 5 / 127)])
    finally:
        dev.close()
        vdev.close()
        for x in senders:
            x.close()
