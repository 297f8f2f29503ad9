"""The OSC backend: the pure message mapping, the dispatcher, and the driver over loopback UDP with python-osc's
SimpleUDPClient as the sender.
"""

from __future__ import annotations

import math
import socket
import time

import pytest
from pythonosc.osc_bundle_builder import OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.udp_client import SimpleUDPClient

import devices
from devices import STATUS, ControlEvent, DeviceError, EventQueue
from devices.osc import OscDevice, enumerate_devices, make_dispatcher, message_events, parse_address


def clock() -> float:
    return time.monotonic() + 1000.0


@pytest.fixture
def osc():
    """Open OSC devices through devices.open_device (port 0 unless given) and close them at the end."""
    devs = []

    def _open(spec: str = "osc://127.0.0.1:0") -> tuple[OscDevice, EventQueue, SimpleUDPClient]:
        events = EventQueue()
        dev = devices.open_device(spec, events, clock)
        devs.append(dev)
        status = events.get(timeout=1)
        assert (status.control, status.value) == (STATUS, 1.0)
        return dev, events, SimpleUDPClient("127.0.0.1", dev.port)

    yield _open
    for dev in devs:
        dev.close()


def wait_events(events: EventQueue, n: int, timeout: float = 2.0) -> list[ControlEvent]:
    got: list[ControlEvent] = []
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        e = events.get(timeout=0.05)
        if e is not None:
            got.append(e)
    assert len(got) == n, got
    return got


# ---- pure ----------------------------------------------------------------------------------------------------
def test_one_argument_is_one_event_at_the_address():
    events, ignored = message_events("tablet", "/face/jaw", [0.75], 5.0)
    assert events == [ControlEvent("tablet", "/face/jaw", 0.75, 5.0, "continuous")] and ignored == []


def test_several_arguments_are_indexed_by_position():
    events, ignored = message_events("t", "/face/brows", [0.1, 2, "label", True, float("nan"), -3.5], 1.0)
    assert [(e.control, e.value, e.kind) for e in events] == [
        ("/face/brows/0", 0.1, "continuous"),
        ("/face/brows/1", 2.0, "continuous"),
        ("/face/brows/3", 1.0, "button"),
        ("/face/brows/5", -3.5, "continuous"),
    ]
    assert ignored[0] == "label" and math.isnan(ignored[1])


def test_values_are_not_clipped_and_odd_arguments_are_ignored():
    assert message_events("t", "/x", [7.5], 0.0)[0][0].value == 7.5
    assert message_events("t", "/x", [False], 0.0)[0][0].value == 0.0
    for arg in ("text", b"blob", None, [1.0, 2.0]):
        assert message_events("t", "/x", [arg], 0.0) == ([], [arg])
    assert message_events("t", "/x", [], 0.0) == ([], [])


def test_parse_address():
    spec = devices.parse_spec
    assert parse_address(spec("osc://127.0.0.1:9001")) == ("127.0.0.1", 9001)
    assert parse_address(spec("osc://:9002")) == ("127.0.0.1", 9002)
    assert parse_address(spec("osc://9003")) == ("127.0.0.1", 9003)
    assert parse_address(spec("osc://0.0.0.0")) == ("0.0.0.0", 9000)
    assert parse_address(spec("osc://[::1]:9004")) == ("::1", 9004)
    assert parse_address(spec("osc://localhost:0")) == ("localhost", 0)
    for bad in ("osc://127.0.0.1:x", "osc://127.0.0.1:70000", "osc://:-1"):
        with pytest.raises(DeviceError, match="is not a UDP port"):
            parse_address(spec(bad))


def test_dispatcher_sends_every_address_to_the_handler_and_bundles_at_once():
    seen = []
    dispatcher = make_dispatcher(lambda address, *args: seen.append((address, args)))
    msg = OscMessageBuilder("/a/b")
    msg.add_arg(0.5)
    msg.add_arg(3)
    replies = dispatcher.call_handlers_for_packet(msg.build().dgram, ("127.0.0.1", 1))
    assert seen == [("/a/b", (0.5, 3))] and replies == []
    bundle = OscBundleBuilder(time.time() + 60)  # a time tag a minute ahead is not waited for
    inner = OscMessageBuilder("/later")
    inner.add_arg(1.0)
    bundle.add_content(inner.build())
    t0 = time.monotonic()
    dispatcher.call_handlers_for_packet(bundle.build().dgram, ("127.0.0.1", 1))
    assert seen[-1] == ("/later", (1.0,)) and time.monotonic() - t0 < 0.5


# ---- over UDP ------------------------------------------------------------------------------------------------
def test_single_and_multi_argument_messages_arrive(osc):
    dev, events, client = osc()
    assert dev.port != 0 and dev.name == "127.0.0.1:0"
    t0 = clock()
    client.send_message("/face/jaw", 0.25)
    (jaw,) = wait_events(events, 1)
    assert (jaw.device, jaw.control, jaw.value, jaw.kind) == (dev.name, "/face/jaw", 0.25, "continuous")
    assert t0 <= jaw.t <= clock()
    client.send_message("/face/brows", [0.1, 0.2, "x", True])
    got = wait_events(events, 3)
    assert [e.control for e in got] == ["/face/brows/0", "/face/brows/1", "/face/brows/3"]
    assert [e.value for e in got] == pytest.approx([0.1, 0.2, 1.0], abs=1e-6)  # OSC floats are 32-bit
    assert got[2].kind == "button"
    client.send_message("/face/smile", 1)
    assert wait_events(events, 1)[0].value == 1.0
    assert dev.stats.messages == 3 and dev.stats.events == 5 and dev.stats.ignored_args == 1
    assert "/face/brows 'x'" in dev.stats.summary()


def test_bound_to_localhost_by_default(osc):
    for spec in ("osc://:0", "osc://0"):
        dev, _, _ = osc(spec)
        assert dev.host == "127.0.0.1" and dev.address == ("127.0.0.1", dev.port)
        assert dev._server.socket.getsockname() == ("127.0.0.1", dev.port)


def test_a_burst_arrives_whole_and_in_order(osc):
    _, events, client = osc()
    for i in range(500):  # 20 messages a millisecond: a busy sender (UDP drops what overflows the buffer)
        client.send_message("/fader", i / 500)
        if i % 20 == 19:
            time.sleep(0.001)
    got = wait_events(events, 500)
    assert [e.value for e in got] == pytest.approx([i / 500 for i in range(500)], abs=1e-6)


def test_non_osc_datagrams_are_counted_not_fatal(osc):
    dev, events, client = osc()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(b"hello, not OSC", ("127.0.0.1", dev.port))
    client.send_message("/ok", 0.5)
    assert wait_events(events, 1)[0].control == "/ok"
    assert dev.stats.bad_packets == 1 and dev.status == "open"


def test_close_stops_the_server_promptly(osc):
    dev, events, client = osc()
    port, thread = dev.port, dev._thread
    assert thread is not None and thread.daemon and thread.name.startswith("facepuppet-osc-")
    t0 = time.monotonic()
    dev.close()
    assert time.monotonic() - t0 < 0.3
    assert not thread.is_alive() and dev.status == "closed"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))  # the port is free again
    dev.close()


def test_a_port_in_use_is_a_device_error(osc):
    dev, _, _ = osc()
    with pytest.raises(DeviceError, match=f"cannot listen on UDP 127.0.0.1:{dev.port}"):
        devices.open_device(f"osc://127.0.0.1:{dev.port}", EventQueue())


def test_enumerate_describes_the_default_listener():
    (info,) = enumerate_devices()
    assert info.scheme == "osc" and info.spec == "osc://127.0.0.1:9000"
    assert parse_address(devices.parse_spec(info.spec)) == ("127.0.0.1", 9000)
