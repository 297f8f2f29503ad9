"""The MIDI backend on real ports: a private JACK server (dummy driver), an rtmidi sender, facepuppet's driver.

Skips cleanly where jackd or python-rtmidi's JACK support is missing. Sends are paced (JACK drops bursts of
more than about 80 messages within one period).
"""

from __future__ import annotations

import itertools
import os
import signal
import time

import pytest

import devices
from devices import STATUS, ControlEvent, DeviceError, EventQueue
from tests.jack import Sender, private_jack

rtmidi = pytest.importorskip("rtmidi")
midi = pytest.importorskip("devices.midi")

_ids = itertools.count()


# ---- spec checks (no server needed) -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("midi://x?api=oss", "api='oss' is not a MIDI API; write one of alsa, jack, coremidi, winmm"),
        ("midi://x?api=jack&channel=17", "channel=17 is not a MIDI channel; write 1 to 16"),
        ("midi://x?api=jack&channel=one", "channel='one' is not an integer"),
        ("midi://x?api=jack&profile=nosuch", "no MIDI profile 'nosuch'"),
        ("midi://virtual:?api=jack", "name the port"),
    ],
)
def test_bad_specs_are_device_errors(spec, message):
    with pytest.raises(DeviceError, match=message.replace("?", r"\?").replace("(", r"\(")):
        devices.backend("midi").open_device(devices.parse_spec(spec), EventQueue())


def test_api_names():
    assert midi.api_name("UNIX_JACK") == "jack" and midi.api_name("Jack") == "jack"
    assert "jack" in midi.compiled_apis()


def test_mido_backend_variable(monkeypatch):
    monkeypatch.setenv("MIDO_BACKEND", "mido.backends.rtmidi/UNIX_JACK")
    assert midi.env_api() == "jack"
    monkeypatch.setenv("MIDO_BACKEND", "mido.backends.portmidi")
    with pytest.raises(DeviceError, match="reads MIDI through mido.backends.rtmidi"):
        midi.env_api()
    monkeypatch.delenv("MIDO_BACKEND")
    assert midi.env_api() is None


def test_same_port_ignores_alsa_addresses():
    assert midi.same_port("nanoKONTROL2:nanoKONTROL2 MIDI 1 20:0", "nanoKONTROL2:nanoKONTROL2 MIDI 1 24:0")
    assert not midi.same_port("a:b 20:0", "a:c 20:0")


# ---- the JACK server -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def jack():
    """A private JACK server for this module (see tests/jack.py); yields its name."""
    with private_jack("facepuppet-test") as name:
        yield name


@pytest.fixture
def sender(jack):
    made: list[Sender] = []

    def make(client: str | None = None, connect_to: str | None = None) -> Sender:
        s = Sender(client or f"fp-sender-{os.getpid()}-{next(_ids)}", connect_to=connect_to)
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


@pytest.fixture
def opened():
    devs = []

    def open_(spec: str, wait: bool = True):
        events = EventQueue()
        dev = devices.open_device(spec, events, wait=wait)
        devs.append(dev)
        return dev, events

    yield open_
    for d in devs:
        d.close()


def collect(events: EventQueue, n: int, timeout: float = 2.0, status: bool = False) -> list[ControlEvent]:
    """The next ``n`` events (status events left out unless ``status``), waiting up to ``timeout`` seconds."""
    out: list[ControlEvent] = []
    deadline = time.monotonic() + timeout
    while len(out) < n:
        e = events.get(max(0.0, deadline - time.monotonic()))
        if e is None:
            break
        if status or e.control != STATUS:
            out.append(e)
    return out


def wait_status(events: EventQueue, value: float, timeout: float = 3.0) -> ControlEvent | None:
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        e = events.get(left)
        if e is not None and e.control == STATUS and e.value == value:
            return e
    return None


def exchange(s: Sender, events: EventQueue, messages: list[list[int]], expected, tries: int = 3):
    """Send ``messages`` paced and return their events (and the send times) once they are ``expected``: a list
    of (control, value) pairs, or a check of the events for an answer of ``n`` events given as ``(n, check)``.

    JACK without realtime scheduling on a busy machine has xruns, and a client that misses a period loses that
    period's MIDI (about 1 message in 2000 here), so a short or wrong answer is sent again, up to ``tries``
    times. A driver that names or reads a message wrongly fails every try.
    """
    n, check = (len(expected), lambda got: [(e.control, e.value) for e in got] == expected)
    if isinstance(expected, tuple):
        n, check = expected
    answers = []
    for _ in range(tries):
        times = s.send(*messages)
        got = collect(events, n, timeout=0.3)
        if len(got) == n and check(got):
            return got, times
        answers.append([(e.control, e.value) for e in got + collect(events, 100, timeout=0.05)])
    pytest.fail(f"sent {messages}, expected {expected}; got {answers}")


def cc(n: int, v: int, ch: int = 1) -> list[int]:
    return [0xB0 | (ch - 1), n, v]


def write_profile(tmp_path, body: str) -> str:
    path = tmp_path / "box.toml"
    path.write_text('name = "Test box"\nmatch = []\n[controls]\n' + body)
    return str(path)


# ---- events through JACK -------------------------------------------------------------------------------------
def test_paced_ccs_and_notes_arrive_with_names_values_and_times(sender, opened):
    s = sender()
    dev, events = opened(f"midi://{s.name}?api=jack&profile=none")
    assert dev.status == "open" and dev.port_name == s.name and dev.api == "jack"
    assert events.get(1.0).control == STATUS
    # not timed: the first message after a new connection waits for JACK's new graph (tens of ms here)
    exchange(s, events, [cc(8, 1)], [("cc8", 1 / 127)])
    lat = []
    for v in range(0, 128, 8):
        got, sent = exchange(s, events, [cc(7, v)], [("cc7", v / 127)])
        assert got[0].device == s.name and got[0].kind == "continuous"
        lat.append(got[0].t - sent[0])
    got, _ = exchange(s, events, [[0x90, 36, 127], [0x80, 36, 0]], [("note36", 1.0), ("note36", 0.0)])
    assert [e.kind for e in got] == ["button", "button"]
    exchange(s, events, [[0x90, 37, 64], [0x90, 37, 0]], [("note37", 64 / 127), ("note37", 0.0)])
    exchange(s, events, [[0xE0, 0, 64], [0xE0, 0, 0]], [("pitchbend", 0.0), ("pitchbend", -1.0)])
    assert all(0 <= x < 0.05 for x in lat), lat  # stamped at arrival, after the send


def test_14bit_nrpn_and_relative_encoder_on_real_ports(sender, opened, tmp_path):
    s = sender()
    prof = write_profile(
        tmp_path,
        'big = { cc = 1, bits = 14 }\ncut = { nrpn = 300 }\nenc = { cc = 16, relative = "twos_complement" }\n',
    )
    _, events = opened(f"midi://{s.name}?api=jack&profile={prof}")

    def lands(name: str, value: float):
        return (2, lambda got: [e.control for e in got] == [name, name] and got[-1].value == value)

    exchange(s, events, [cc(1, 12345 >> 7), cc(33, 12345 & 127)], lands("big", 12345 / 16383))
    exchange(s, events, [cc(99, 2), cc(98, 44), cc(6, 100), cc(38, 5)], lands("cut", (100 * 128 + 5) / 16383))
    exchange(s, events, [cc(99, 2), cc(98, 44), cc(38, 9), cc(6, 1)], lands("cut", (1 * 128 + 9) / 16383))
    for sent, steps in ((1, 1.0), (3, 3.0), (127, -1.0), (125, -3.0)):
        got, _ = exchange(s, events, [cc(16, sent)], [("enc", steps)])
        assert got[0].kind == "relative"


def test_channel_filter_on_real_ports(sender, opened):
    s = sender()
    _, events = opened(f"midi://{s.name}?api=jack&channel=2")
    msgs = [cc(7, 1, ch=1), cc(7, 2, ch=2), cc(7, 3, ch=3), cc(7, 4, ch=2)]
    exchange(s, events, msgs, [("cc7", 2 / 127), ("cc7", 4 / 127)])  # channel 3's came between them


def test_profile_chosen_by_port_name(sender, opened):
    s = sender(f"nanoKONTROL2 sim {os.getpid()}")
    dev, events = opened(f"midi://{s.name}?api=jack")
    assert dev.profile is not None and dev.profile.id == "nanokontrol2"
    got, _ = exchange(s, events, [cc(0, 127), cc(32, 127)], [("fader1", 1.0), ("solo1", 1.0)])
    assert [e.kind for e in got] == ["continuous", "button"]


def test_disconnect_then_reconnect_when_the_port_comes_back(sender, opened):
    client = f"fp-replug-{os.getpid()}"
    s = sender(client)
    dev, events = opened(f"midi://{client}?api=jack&profile=none")
    assert wait_status(events, 1.0) is not None
    exchange(s, events, [cc(7, 10)], [("cc7", 10 / 127)])
    s.close()  # the JACK port is unregistered
    gone = wait_status(events, 0.0, timeout=2.0)
    assert gone is not None and dev.status == "disconnected" and "went away" in (dev.error or "")
    s2 = sender(client)  # a port of the same name comes back
    assert wait_status(events, 1.0, timeout=5.0) is not None and dev.status == "open"  # slow when loaded
    exchange(s2, events, [cc(7, 20), cc(7, 30)], [("cc7", 20 / 127), ("cc7", 30 / 127)])


@pytest.mark.parametrize("sig", [signal.SIGSEGV, signal.SIGKILL], ids=["segfault", "killed"])
def test_a_crash_of_the_midi_process_is_a_disconnect_and_a_fresh_one_reads_on(sender, opened, sig):
    s = sender()
    dev, events = opened(f"midi://{s.name}?api=jack&profile=none")
    assert wait_status(events, 1.0) is not None
    exchange(s, events, [cc(7, 10)], [("cc7", 10 / 127)])
    old = dev._host.pid
    os.kill(old, sig)  # what rtmidi's JACK thread did under load: the process that holds the clients dies
    assert wait_status(events, 0.0, timeout=2.0) is not None
    assert "the MIDI process crashed" in (dev.error or ""), dev.error
    assert signal.Signals(sig).name in dev.error
    assert wait_status(events, 1.0, timeout=5.0) is not None and dev.status == "open", dev.error
    assert dev._host.pid != old
    exchange(s, events, [cc(7, 20), cc(7, 30)], [("cc7", 20 / 127), ("cc7", 30 / 127)])
    with pytest.raises(ProcessLookupError):  # the crashed one was reaped, not left a zombie
        os.kill(old, 0)


def test_wait_false_connects_when_the_port_appears(sender, opened):
    client = f"fp-late-{os.getpid()}"
    dev, events = opened(f"midi://{client}?api=jack", wait=False)
    assert dev.status in ("connecting", "disconnected")
    s = sender(client)
    assert wait_status(events, 1.0, timeout=2.0) is not None
    exchange(s, events, [cc(1, 127)], [("cc1", 1.0)])


def test_missing_and_ambiguous_ports_are_device_errors(sender, opened):
    with pytest.raises(DeviceError, match="no MIDI input port matches 'no-such-port-here'"):
        opened("midi://no-such-port-here?api=jack")
    a, b = sender(f"fp-amb-{os.getpid()}-a"), sender(f"fp-amb-{os.getpid()}-b")
    with pytest.raises(DeviceError, match="matches several MIDI input ports") as info:
        opened(f"midi://fp-amb-{os.getpid()}?api=jack")
    assert a.name in str(info.value) and b.name in str(info.value)


def test_virtual_input_is_played_by_other_software(sender, opened):
    port = f"fp-virtual-{os.getpid()}"
    dev, events = opened(f"midi://virtual:{port}?api=jack")
    assert dev.virtual and dev.port_name == f"{midi.VIRTUAL_CLIENT}:{port}"
    player = sender(f"fp-player-{os.getpid()}", connect_to=dev.port_name)
    time.sleep(0.02)
    exchange(player, events, [cc(11, 0), cc(11, 127)], [("cc11", 0.0), ("cc11", 1.0)])


def test_mido_backend_selects_jack_when_no_api_is_given(sender, opened, monkeypatch):
    monkeypatch.setenv("MIDO_BACKEND", "mido.backends.rtmidi/UNIX_JACK")
    s = sender()
    dev, events = opened(f"midi://{s.name}")
    assert dev.api == "jack"
    exchange(s, events, [cc(2, 127)], [("cc2", 1.0)])


def test_without_an_api_the_port_is_found_on_whichever_api_has_it(sender, opened, monkeypatch):
    monkeypatch.delenv("MIDO_BACKEND", raising=False)
    s = sender()
    dev, events = opened(f"midi://{s.name}")  # ALSA first where it works, then JACK
    assert dev.api == "jack"
    exchange(s, events, [cc(3, 0)], [("cc3", 0.0)])


def test_enumerate_lists_jack_ports_with_their_api_and_profile(sender, monkeypatch):
    monkeypatch.setenv("MIDO_BACKEND", "mido.backends.rtmidi/UNIX_JACK")
    s = sender(f"MIDI Mix sim {os.getpid()}")
    infos = midi.enumerate_devices()
    mine = [i for i in infos if i.spec == f"midi://{s.name}?api=jack"]
    assert len(mine) == 1 and mine[0].scheme == "midi"
    assert "JACK" in mine[0].description and "midimix" in mine[0].description
    assert devices.parse_spec(mine[0].spec).target == s.name
    assert any(i.spec.startswith("midi://virtual:") for i in infos)
