"""Live senders: spec checks, the wire format against python-osc, the queue that never blocks, and real
receivers: python-osc on loopback UDP for VMC and plain OSC, a JACK port for MIDI."""

from __future__ import annotations

import math
import os
import socket
import threading
import time

import numpy as np
import pytest
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder

from puppet.capture.arkit import ARKIT_NAMES, arkit_from_rig
from puppet.errors import FacepuppetError, UsageError
from puppet.export import send as send_mod
from puppet.export.send import (
    Destination,
    DestinationDown,
    Sender,
    SendError,
    Senders,
    arkit_matrix,
    cc_values,
    host_port,
    make_destination,
    open_senders,
    parse_send_spec,
)
from puppet.export.vmc import OscFrames, VmcFrames, head_quaternion
from puppet.face.model import FaceModel
from tests.jack import Receiver, private_jack
from tests.osc_receiver import APPLY, OscReceiver

JAW = ARKIT_NAMES.index("JawOpen")


@pytest.fixture(scope="module")
def stage():
    from puppet.live.stage import open_stage

    return open_stage()  # the embedded default: the real performance's model on the rig


def marker_model(k: int = 3) -> FaceModel:
    rng = np.random.default_rng(0)
    comps = np.linalg.qr(rng.normal(size=(12, k)))[0].T
    return FaceModel(np.zeros(12), comps, np.ones(k), np.full(k, 1 / k))


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---- specs -------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("spec", "says"),
    [
        ("vmc//127.0.0.1", "is not a sender spec; write one of vmc://HOST:PORT"),
        ("ftp://example", "cannot send to 'ftp'"),
        ("vmc://127.0.0.1:99999", "'99999' is not a UDP port; write the receiver's port, 1 to 65535"),
        ("vmc://127.0.0.1:0", "'0' is not a UDP port"),
        ("osc://:x", "'x' is not a UDP port"),
        ("vmc://:39539?colour=red", "unknown option 'colour' for vmc://; known: ok, time"),
        ("vmc://?ok=maybe", "ok='maybe' is not on or off; write ok=1 or ok=0"),
        ("osc://?prefix=face", "prefix='face' is not an OSC address"),
        ("midi://?api=jack", "name the port"),
        ("midi://virtual:x?bits=8", "bits=8; write bits=14"),
        ("midi://virtual:x?channel=17", "channel=17 is out of range; write 1 to 16"),
        ("midi://virtual:x?cc=30", "7 components from cc=30 reach CC 36; a 14-bit pair needs CC n below 32"),
        ("midi://virtual:x?bits=7&cc=115", "reach CC 121"),
        ("midi://virtual:x?api=oss", "api='oss' is not a MIDI API"),
        ("midi://virtual:x?cc=one", "cc='one' is not an integer"),
    ],
)
def test_bad_specs_are_one_line_errors_naming_the_spec(spec, says, stage):
    with pytest.raises(SendError) as info:
        make_destination(spec, stage.model)
    text = str(info.value)
    assert says in text and "\n" not in text
    assert text.startswith(spec) or text.startswith(repr(spec))
    assert isinstance(info.value, UsageError) and isinstance(info.value, FacepuppetError)


def test_host_and_port_default_to_loopback_and_the_schemes_port():
    def hp(text: str, port: int = 39539):
        return host_port(parse_send_spec(text), port)

    assert hp("vmc://") == ("127.0.0.1", 39539)
    assert hp("vmc://:4000") == ("127.0.0.1", 4000) and hp("vmc://4001") == ("127.0.0.1", 4001)
    assert hp("vmc://192.168.1.20:39540") == ("192.168.1.20", 39540)  # a host given is used as is
    assert hp("vmc://0.0.0.0") == ("0.0.0.0", 39539)
    assert hp("osc://[::1]:9001", 9000) == ("::1", 9001)
    assert parse_send_spec("midi://virtual:face%20out?bits=7").target == "virtual:face out"


def test_vmc_needs_a_rig_and_osc_and_midi_do_not():
    model = marker_model()
    with pytest.raises(SendError, match=r"vmc://: this face model has no rig .* osc:// or midi://"):
        make_destination("vmc://", model)
    osc = make_destination("osc://", model)
    frame = OscBundle(osc.datagram(0.5, np.array([1.0, -2.0, 0.5]), None))
    assert [m.address for m in frame] == [
        "/facepuppet/time",
        "/facepuppet/pc1",
        "/facepuppet/pc2",
        "/facepuppet/pc3",
    ]
    make_destination("midi://virtual:x", model)


# ---- what goes on the wire (pure) -----------------------------------------------------------------------------
def test_cc_values_map_the_limits_onto_the_controller_range():
    lim = np.array([3.0, 3.0, 2.0, 3.0, 3.0])
    c = np.array([-3.0, 3.0, 0.0, 9.0, 1.5])
    assert cc_values(c, lim).tolist() == [0, 16383, 8192, 16383, round(4.5 / 6 * 16383)]
    assert cc_values(c, lim, bits=7).tolist() == [0, 127, 64, 127, round(4.5 / 6 * 127)]
    assert cc_values(np.array([-1.0]), np.array([2.0])).tolist() == [round(16383 / 4)]


def test_the_arkit_matrix_is_arkit_from_rig(stage):
    model = stage.model
    w = model.rig_weights(stage.scores[::50].astype(np.float64))
    np.testing.assert_allclose(w @ arkit_matrix(model), arkit_from_rig(w, model.rig_names), atol=1e-12)


def _matrix(axis: str, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return {
        "x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
        "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
        "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]),
    }[axis]


def _quat_matrix(x: float, y: float, z: float, w: float) -> np.ndarray:
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_the_head_quaternion_is_unitys_euler_order():
    yaw = 0.3
    assert head_quaternion(yaw, 0.0, 0.0) == pytest.approx((0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2)))
    assert head_quaternion(0.0, 0.2, 0.0) == pytest.approx((math.sin(0.1), 0.0, 0.0, math.cos(0.1)))
    assert head_quaternion(0.0, 0.0, -0.4) == pytest.approx((0.0, 0.0, math.sin(-0.2), math.cos(0.2)))
    rng = np.random.default_rng(1)
    for y, p, r in rng.uniform(-1.2, 1.2, size=(20, 3)):
        q = head_quaternion(y, p, r)
        assert np.linalg.norm(q) == pytest.approx(1.0)
        # Quaternion.Euler(pitch, yaw, roll): roll about z, then pitch about x, then yaw about y
        want = _matrix("y", y) @ _matrix("x", p) @ _matrix("z", r)
        np.testing.assert_allclose(_quat_matrix(*q), want, atol=1e-12)


def test_vmc_bundles_are_byte_for_byte_what_python_osc_builds():
    rng = np.random.default_rng(2)
    weights = rng.uniform(0, 1, 52)
    head = (0.1, -0.2, 0.05)
    for with_head in (False, True):
        data = VmcFrames().encode(weights, 12.5, head if with_head else None)
        b = OscBundleBuilder(IMMEDIATELY)

        def add(address, *args, b=b):
            m = OscMessageBuilder(address)
            for a in args:
                m.add_arg(a)
            b.add_content(m.build())

        add("/VMC/Ext/OK", 1)
        add("/VMC/Ext/T", 12.5)
        if with_head:
            add("/VMC/Ext/Bone/Pos", "Head", 0.0, 0.0, 0.0, *head_quaternion(*head))
        for name, w in zip(ARKIT_NAMES, weights, strict=True):
            add("/VMC/Ext/Blend/Val", name, float(w))
        add("/VMC/Ext/Blend/Apply")
        assert data == b.build().dgram
    bundle = OscBundle(VmcFrames(ok=False, time=False).encode(weights))
    assert [m.address for m in bundle][-2:] == ["/VMC/Ext/Blend/Val", APPLY] and bundle.num_contents == 53
    assert [m.params[0] for m in list(bundle)[:52]] == list(ARKIT_NAMES)


def test_plain_osc_frames_hold_coefficients_weights_head_and_time():
    frames = OscFrames(3, ["JawOpen", "EyeBlinkLeft"], prefix="/face")
    bundle = OscBundle(frames.encode([1.5, -0.25, 0.0], [0.75, 0.125], 2.0, (0.5, -0.5, 0.25)))
    got = {m.address: m.params for m in bundle}
    assert got == {
        "/face/time": [2.0],
        "/face/pc1": [1.5],
        "/face/pc2": [-0.25],
        "/face/pc3": [0.0],
        "/face/arkit/JawOpen": [0.75],
        "/face/arkit/EyeBlinkLeft": [0.125],
        "/face/head": [0.5, -0.5, 0.25],
    }
    assert "/face/head" not in {m.address for m in OscBundle(frames.encode([0, 0, 0], [0, 0], 0.0))}


# ---- the queue -------------------------------------------------------------------------------------------------
class Held(Destination):
    """A destination that holds every send until released (a receiver that has stalled)."""

    def __init__(self):
        self.release = threading.Event()
        self.times: list[float] = []

    def send(self, t, coeffs, head):
        self.release.wait(5)
        self.times.append(t)


def test_send_never_waits_for_the_destination_and_drops_the_oldest(stage):
    held = Held()
    s = Sender("osc://", stage.model, queue_frames=4, destination=held)
    try:
        assert s._thread.daemon and s._thread.name == "facepuppet-send-osc://"
        c = stage.scores[0]
        worst = 0.0
        for i in range(20):
            t0 = time.perf_counter()
            s.send(i / 60, c)
            worst = max(worst, time.perf_counter() - t0)
            time.sleep(0.001)
        assert worst < 0.005  # queued, never waited for
        held.release.set()
        assert s.flush(2.0)
        # the first frame was taken before the stall; of the rest, the queue kept the newest four
        assert held.times == pytest.approx([0.0, 16 / 60, 17 / 60, 18 / 60, 19 / 60])
        assert s.dropped == 15 and s.sent == 5 and s.failed == 0
        assert "15 dropped" in s.summary()
    finally:
        s.close()
    assert s.status == "closed" and not s._thread.is_alive()
    s.send(1.0, c)  # after close: ignored
    s.close()


class Flaky(Destination):
    def __init__(self):
        self.calls = 0

    def send(self, t, coeffs, head):
        self.calls += 1
        if self.calls <= 3:
            raise DestinationDown("flaky://: the far end is away; start it")
        if self.calls == 4:
            raise RuntimeError("a bug")


def test_a_failure_is_handed_out_once_and_the_thread_goes_on(stage, monkeypatch):
    monkeypatch.setattr(send_mod, "RECOVER_S", 0.0)
    s = Sender("osc://", stage.model, destination=Flaky())
    group = Senders([s])
    try:
        for i in range(3):
            group.send(i, stage.scores[0])
        assert s.flush(2.0)
        assert s.status == "down" and group.errors == ["flaky://: the far end is away; start it"]
        assert group.new_errors() == ["flaky://: the far end is away; start it"]
        assert group.new_errors() == [] and s.failed == 3
        group.send(3, stage.scores[0])
        assert s.flush(2.0) and s.error == "osc://: RuntimeError: a bug"
        assert group.new_errors() == []  # still the same time down
        group.send(4, stage.scores[0])
        assert s.flush(2.0) and s.status == "sending" and s.error is None and group.errors == []
        assert s.sent == 1 and s._thread.is_alive()
    finally:
        group.close()


# ---- over loopback UDP, received by python-osc ----------------------------------------------------------------
@pytest.mark.system
def test_vmc_frames_arrive_with_their_blendshapes_and_head(stage):
    model = stage.model
    with OscReceiver() as rx:
        senders = open_senders([f"vmc://127.0.0.1:{rx.port}"], model)
        n = 40
        for i in range(n):
            senders.send(i / 60, stage.scores[i], stage.head[i])
            time.sleep(0.002)
        senders.close()
        assert rx.wait(lambda: rx.count(APPLY) >= n, 3.0)
        frames = rx.vmc_frames()
        assert rx.datagrams == n and len(frames) == n  # one bundle a frame, every one applied
    want = model.rig_weights(stage.scores[:n].astype(np.float64)) @ arkit_matrix(model)
    got = np.array([[f[name] for name in ARKIT_NAMES] for f in frames])
    np.testing.assert_allclose(got, want, atol=1e-6)  # float32 on the wire
    assert got.min() >= 0.0 and got.max() <= 1.0 and got[:, JAW].max() > 0.05
    heads = np.array([f["_head"] for f in frames])
    np.testing.assert_allclose(heads[:, :3], 0.0)
    want_q = np.array([head_quaternion(*h) for h in stage.head[:n]])
    np.testing.assert_allclose(heads[:, 3:], want_q, atol=1e-6)
    assert [f["_t"] for f in frames] == pytest.approx(np.arange(n) / 60, abs=1e-6)
    ok = [m for m in rx.messages if m[1] == "/VMC/Ext/OK"]
    assert len(ok) == n and ok[0][2] == (1,)


@pytest.mark.system
def test_vmc_without_ok_time_or_head(stage):
    with OscReceiver() as rx:
        s = Sender(f"vmc://127.0.0.1:{rx.port}?ok=0&time=0", stage.model)
        s.send(0.0, stage.scores[5])
        s.close()
        assert rx.wait(lambda: rx.count(APPLY) == 1, 2.0)
    addresses = {a for _, a, _ in rx.messages}
    assert addresses == {"/VMC/Ext/Blend/Val", APPLY}


@pytest.mark.system
def test_plain_osc_bundles_carry_the_coefficients_and_the_arkit_weights(stage):
    model = stage.model
    with OscReceiver() as rx:
        s = Sender(f"osc://127.0.0.1:{rx.port}", model)
        for i in range(5):
            s.send(i / 60, stage.scores[i * 10], stage.head[i * 10] if i % 2 else None)
            time.sleep(0.002)
        s.close()
        assert rx.wait(lambda: rx.datagrams == 5 and rx.count("/facepuppet/time") == 5, 2.0)
    by_frame: dict[int, dict] = {}
    for dgram, address, args in rx.messages:
        by_frame.setdefault(dgram, {})[address] = args
    assert len(by_frame) == 5
    for i, frame in enumerate(by_frame.values()):
        c = stage.scores[i * 10].astype(np.float64)
        got_c = [frame[f"/facepuppet/pc{j + 1}"][0] for j in range(model.k)]
        np.testing.assert_allclose(got_c, c, atol=1e-5)
        arkit = model.rig_weights(c) @ arkit_matrix(model)
        assert frame["/facepuppet/arkit/JawOpen"][0] == pytest.approx(arkit[JAW], abs=1e-6)
        assert len([a for a in frame if a.startswith("/facepuppet/arkit/")]) == 52
        assert frame["/facepuppet/time"][0] == pytest.approx(i / 60, abs=1e-6)
        if i % 2:
            np.testing.assert_allclose(frame["/facepuppet/head"], stage.head[i * 10], atol=1e-6)
        else:
            assert "/facepuppet/head" not in frame


@pytest.mark.system
def test_a_closed_port_is_reported_once_costs_nothing_and_recovers(stage, monkeypatch):
    monkeypatch.setattr(send_mod, "RECOVER_S", 0.2)
    port = free_udp_port()  # nothing listens there
    group = open_senders([f"vmc://127.0.0.1:{port}"], stage.model)
    (s,) = group
    try:
        worst = 0.0
        for i in range(30):
            t0 = time.perf_counter()
            group.send(i / 60, stage.scores[i])
            worst = max(worst, time.perf_counter() - t0)
            time.sleep(0.002)
        assert group.flush(2.0)
        assert worst < 0.005 and s.status == "down" and s.failed > 0
        said = group.new_errors()
        assert said == [
            f"vmc://127.0.0.1:{port}: nothing is listening on UDP 127.0.0.1:{port} (connection refused); "
            "start the receiver, frames are dropped until it listens"
        ]
        for i in range(10):
            group.send(i / 60, stage.scores[i])
        assert group.flush(2.0) and group.new_errors() == []  # said once
        with OscReceiver(port=port) as rx:  # the receiver starts: frames arrive, the error clears
            deadline = time.monotonic() + 3.0
            while s.status != "sending" and time.monotonic() < deadline:
                group.send(0.0, stage.scores[0])
                time.sleep(0.01)
            assert s.status == "sending" and s.error is None and group.errors == []
            assert rx.wait(lambda: rx.count(APPLY) > 0, 1.0)
    finally:
        group.close()


# ---- MIDI through a JACK dummy server -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def jack():
    """A private JACK server for this module."""
    pytest.importorskip("rtmidi")
    with private_jack("facepuppet-send") as name:
        yield name


class MidiIn(Receiver):
    """A JACK MIDI input connected to the sender's virtual port: every CC it gets, by controller number."""

    def __init__(self, port: str):
        super().__init__(f"fp-recv-{os.getpid()}", port)

    def state(self) -> dict[tuple[int, int], int]:
        """The last value of each (channel, controller)."""
        out = {}
        for status, cc, value in (m for m in self.messages() if len(m) == 3 and m[0] & 0xF0 == 0xB0):
            out[status & 0x0F, cc] = value
        return out


def _wait_open(s: Sender, timeout: float = 3.0) -> None:
    deadline = time.monotonic() + timeout
    while s.status == "connecting" and time.monotonic() < deadline:
        time.sleep(0.01)
    assert s.status == "sending", s.error


def _exchange(s: Sender, rx: MidiIn, c: np.ndarray, want: dict, tries: int = 6) -> None:
    """Send frame ``c`` and wait until the receiver's controllers read ``want``; JACK without realtime
    scheduling can lose a period's MIDI now and then, so a short answer is sent again (through a nudged frame,
    since only changed controllers are sent)."""
    for _ in range(tries):
        s.send(0.0, c)
        deadline = time.monotonic() + 1.0  # a loaded machine answers late
        while time.monotonic() < deadline:
            state = rx.state()
            if all(state.get(key) == v for key, v in want.items()):
                return
            time.sleep(0.005)
        s.send(0.0, c + 0.5)
        time.sleep(0.05)
    pytest.fail(f"wanted {want}, the port read {rx.state()}")


@pytest.mark.parametrize("bits", [14, 7])
def test_midi_control_changes_reach_a_jack_port(jack, stage, bits):
    model = stage.model
    port = f"fp-send-{os.getpid()}-{bits}"
    s = Sender(f"midi://virtual:{port}?api=jack&channel=3&bits={bits}", model)
    try:
        _wait_open(s)
        assert s.destination.port_name == f"facepuppet:{port}"
        rx = MidiIn(f"facepuppet:{port}")
        try:
            rng = np.random.default_rng(bits)
            for c in [np.zeros(model.k), *rng.uniform(-3.5, 3.5, size=(6, model.k))]:
                values = cc_values(c, model.limits, bits)
                if bits == 14:
                    want = {(2, 1 + i): v >> 7 for i, v in enumerate(values)}
                    want |= {(2, 33 + i): v & 127 for i, v in enumerate(values)}
                else:
                    want = {(2, 1 + i): v for i, v in enumerate(values)}
                _exchange(s, rx, c, want)
                time.sleep(0.01)  # paced, like a frame loop
            state = rx.state()
            if bits == 14:  # the pairs read back to the coefficients within a 14-bit step
                got = [(state[2, 1 + i] << 7 | state[2, 33 + i]) / 16383 * 6 - 3 for i in range(model.k)]
                np.testing.assert_allclose(got, np.clip(c, -3, 3), atol=6 / 16383)
        finally:
            rx.close()
    finally:
        s.close()


def test_an_unknown_midi_port_is_down_reported_once_and_costs_nothing(jack, stage):
    group = open_senders([f"midi://no-such-port-{os.getpid()}?api=jack"], stage.model)
    (s,) = group
    try:
        deadline = time.monotonic() + 3.0
        while s.status == "connecting" and time.monotonic() < deadline:
            time.sleep(0.01)
        t0 = time.perf_counter()
        for i in range(20):
            group.send(i / 60, stage.scores[i])
        assert (time.perf_counter() - t0) / 20 < 0.001
        assert group.flush(2.0) and s.status == "down" and s.sent == 0
        assert s.failed + s.dropped == 20  # failed at once, or pushed out of the queue first
        (said,) = group.new_errors()
        assert said.startswith(f"midi://no-such-port-{os.getpid()}?api=jack: no MIDI port matches")
        assert group.new_errors() == []
    finally:
        group.close()
