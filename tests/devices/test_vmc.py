"""The VMC receiver: the pure parser (blendshapes held until Apply, the head bone as yaw, pitch, roll), and the
device over loopback UDP fed by python-osc's client and by facepuppet's own VMC frames."""

from __future__ import annotations

import math
import socket
import time

import numpy as np
import pytest
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.udp_client import SimpleUDPClient

import devices
from devices import STATUS, ControlEvent, DeviceError, EventQueue
from devices.osc import parse_address
from devices.vmc import HEAD_CONTROLS, VmcDevice, VmcParser, enumerate_devices, euler_from_quaternion


def clock() -> float:
    return time.monotonic() + 1000.0


# ---- pure ----------------------------------------------------------------------------------------------------
def test_blendshapes_wait_for_apply_and_are_clipped():
    p = VmcParser("vsf")
    assert p.feed("/VMC/Ext/Blend/Val", ["JawOpen", 0.4], 1.0) == []
    assert p.feed("/VMC/Ext/Blend/Val", ["EyeBlinkLeft", 1.7], 1.1) == []
    assert p.feed("/VMC/Ext/Blend/Val", ["JawOpen", 0.5], 1.2) == []  # the frame's last value counts
    events = p.feed("/VMC/Ext/Blend/Apply", [], 2.0)
    assert events == [
        ControlEvent("vsf", "JawOpen", 0.5, 2.0, "continuous"),
        ControlEvent("vsf", "EyeBlinkLeft", 1.0, 2.0, "continuous"),
    ]
    assert p.feed("/VMC/Ext/Blend/Apply", [], 3.0) == [] and p.frames == 2  # an empty frame
    assert p.feed("/VMC/Ext/Blend/Val", ["MouthSmileLeft", -0.2], 4.0) == []
    assert p.feed("/VMC/Ext/Blend/Apply", [], 4.0)[0].value == 0.0


def test_odd_messages_are_ignored_and_counted():
    p = VmcParser("x")
    for address, args in [
        ("/VMC/Ext/Blend/Val", ["JawOpen"]),
        ("/VMC/Ext/Blend/Val", [3, 0.5]),
        ("/VMC/Ext/Blend/Val", ["JawOpen", float("nan")]),
        ("/VMC/Ext/Blend/Val", ["JawOpen", "0.5"]),
        ("/VMC/Ext/Bone/Pos", ["Head", 0.0, 0.0]),
        ("/face/jaw", [0.5]),
    ]:
        assert p.feed(address, args, 0.0) == []
    assert p.ignored == 6 and p.last_ignored == "/face/jaw 0.5"
    for address, args in [
        ("/VMC/Ext/OK", [1]),
        ("/VMC/Ext/T", [1.5]),
        ("/VMC/Ext/Root/Pos", ["root", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]),
        ("/VMC/Ext/Bone/Pos", ["LeftHand", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]),
    ]:
        assert p.feed(address, args, 0.0) == []
    assert p.ignored == 6


def test_the_head_bone_reads_back_the_senders_yaw_pitch_roll():
    from puppet.export.vmc import head_quaternion

    rng = np.random.default_rng(0)
    for angles in rng.uniform(-1.2, 1.2, size=(50, 3)):
        back = euler_from_quaternion(*head_quaternion(*angles))
        np.testing.assert_allclose(back, angles, atol=1e-12)
    p = VmcParser("x")
    q = head_quaternion(0.3, -0.2, 0.1)
    events = p.feed("/VMC/Ext/Bone/Pos", ["Head", 0.0, 0.1, 0.0, *q], 5.0)
    assert [e.control for e in events] == list(HEAD_CONTROLS) == ["HeadYaw", "HeadPitch", "HeadRoll"]
    assert [e.value for e in events] == pytest.approx([0.3, -0.2, 0.1])
    assert euler_from_quaternion(0.0, 0.0, 0.0, 2.0) == (0.0, 0.0, 0.0)  # normalised first
    assert euler_from_quaternion(*head_quaternion(0.0, math.pi / 2, 0.0))[1] == pytest.approx(math.pi / 2)


def test_specs_default_to_loopback_and_vmcs_port():
    spec = devices.parse_spec
    assert devices.backend("vmc").DEFAULT_PORT == 39539
    assert parse_address(spec("vmc://127.0.0.1"), 39539) == ("127.0.0.1", 39539)
    dev = devices.backend("vmc").open_device(spec("vmc://"), EventQueue())
    assert isinstance(dev, VmcDevice) and dev.address == ("127.0.0.1", 39539)
    dev = devices.backend("vmc").open_device(spec("vmc://0.0.0.0:39540?listen"), EventQueue())
    assert dev.address == ("0.0.0.0", 39540)
    with pytest.raises(DeviceError, match="is not a UDP port"):
        devices.backend("vmc").open_device(spec("vmc://:70000"), EventQueue())
    (info,) = enumerate_devices()
    assert info.scheme == "vmc" and info.spec == "vmc://127.0.0.1:39539"


# ---- over UDP ------------------------------------------------------------------------------------------------
@pytest.fixture
def vmc():
    devs = []

    def _open(spec: str = "vmc://127.0.0.1:0") -> tuple[VmcDevice, EventQueue]:
        events = EventQueue()
        dev = devices.open_device(spec, events, clock)
        devs.append(dev)
        status = events.get(timeout=1)
        assert (status.control, status.value) == (STATUS, 1.0)
        return dev, events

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


@pytest.mark.system
def test_a_vmc_bundle_from_python_osc_becomes_events(vmc):
    dev, events = vmc()
    assert dev.port != 0 and dev._server.socket.getsockname() == ("127.0.0.1", dev.port)
    assert dev._thread.name.startswith("facepuppet-vmc-")
    bundle = OscBundleBuilder(IMMEDIATELY)
    for address, args in [
        ("/VMC/Ext/OK", [1]),
        ("/VMC/Ext/Blend/Val", ["JawOpen", 0.25]),
        ("/VMC/Ext/Blend/Val", ["EyeBlinkRight", 0.75]),
        ("/VMC/Ext/Blend/Apply", []),
    ]:
        m = OscMessageBuilder(address)
        for a in args:
            m.add_arg(a)
        bundle.add_content(m.build())
    client = SimpleUDPClient("127.0.0.1", dev.port)
    client.send(bundle.build())
    got = wait_events(events, 2)
    assert [(e.control, e.value, e.device) for e in got] == [
        ("JawOpen", 0.25, dev.name),
        ("EyeBlinkRight", 0.75, dev.name),
    ]
    client.send_message("/not/vmc", 1.0)
    client.send_message("/VMC/Ext/Blend/Val", ["MouthClose", 0.5])
    client.send_message("/VMC/Ext/Blend/Apply", [])
    assert wait_events(events, 1)[0].control == "MouthClose"
    assert dev.stats.frames == 2 and dev.stats.events == 3 and dev.stats.ignored_args == 1
    assert "2 frames, 3 events, 1 messages ignored (last: /not/vmc 1.0)" in dev.stats.summary()


@pytest.mark.system
def test_facepuppets_vmc_frames_read_back_exactly(vmc):
    from puppet.capture.arkit import ARKIT_NAMES
    from puppet.export.vmc import VmcFrames

    dev, events = vmc()
    frames = VmcFrames()
    rng = np.random.default_rng(3)
    weights = rng.uniform(0, 1, size=(3, 52))
    heads = rng.uniform(-0.5, 0.5, size=(3, 3))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for w, h in zip(weights, heads, strict=True):
            s.sendto(frames.encode(w, 0.0, h), ("127.0.0.1", dev.port))
            time.sleep(0.005)
    got = wait_events(events, 3 * 55)
    for i in range(3):
        frame = {e.control: e.value for e in got[55 * i : 55 * (i + 1)]}
        assert [frame[c] for c in HEAD_CONTROLS] == pytest.approx(heads[i], abs=1e-6)
        np.testing.assert_allclose([frame[n] for n in ARKIT_NAMES], weights[i], atol=1e-7)
