"""The base device class, simulated devices and event-log replay, through their real reader threads."""

import json
import time

import numpy as np
import pytest

import devices
from devices.base import Device, DeviceDisconnected, DeviceError, match_name, parse_spec
from devices.events import STATUS, ControlEvent, EventQueue
from devices.replay import read_log
from devices.sim import load_script

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]


def collect(q: EventQueue, seconds: float, until=None):
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        ev = q.get(timeout=0.02)
        if ev is not None:
            out.append(ev)
            if until and until(out):
                break
    return out


def test_spec_parsing_and_name_matching():
    s = parse_spec("serial:///dev/ttyACM0?baud=115200&channels=a,b")
    assert (s.scheme, s.target, s.params["baud"], s.int_param("baud", 0)) == (
        "serial",
        "/dev/ttyACM0",
        "115200",
        115200,
    )
    assert parse_spec("hid://054c:09cc").target == "054c:09cc"
    assert parse_spec("osc://127.0.0.1:9000").target == "127.0.0.1:9000"
    assert parse_spec("sim://mappings/sim_demo.toml").target == "mappings/sim_demo.toml"
    with pytest.raises(DeviceError, match="unknown device kind"):
        parse_spec("usb://x")
    with pytest.raises(DeviceError, match="not a device spec"):
        parse_spec("nanoKONTROL2")
    ports = ["nanoKONTROL2 MIDI 1", "nanoKONTROL2 MIDI 2", "X-TOUCH MINI"]
    assert match_name("x-touch", ports) == "X-TOUCH MINI"
    with pytest.raises(DeviceError, match="several") as info:
        match_name("nano", ports)
    assert "MIDI 1" in str(info.value) and "MIDI 2" in str(info.value)
    with pytest.raises(DeviceError, match="available"):
        match_name("launchpad", ports)


class Flaky(Device):
    """A device whose transport can be pulled and plugged back: a small fake passed in, not a patch."""

    scheme = "sim"
    reconnect_interval = 0.02

    def __init__(self, events):
        super().__init__(parse_spec("sim://flaky"), events, name="flaky")
        self.plugged = True
        self.n = 0

    def _connect(self):
        if not self.plugged:
            raise DeviceError("flaky: not connected")

    def _read(self):
        time.sleep(0.005)
        if not self.plugged:
            raise DeviceDisconnected("unplugged")
        self.n += 1
        return [ControlEvent(self.name, "v", float(self.n), self.clock())]

    def _disconnect(self):
        pass


def test_a_disconnect_is_an_event_and_the_device_comes_back():
    q = EventQueue()
    dev = Flaky(q).open()
    assert dev.status == "open"
    assert collect(q, 1.0, lambda e: sum(x.control == "v" for x in e) >= 3)
    dev.plugged = False
    evs = collect(q, 1.0, lambda e: any(x.control == STATUS and x.value == 0 for x in e))
    assert evs[-1].control == STATUS and evs[-1].value == 0.0 and evs[-1].kind == "status"
    assert dev.status == "disconnected"
    dev.plugged = True
    evs = collect(q, 1.0, lambda e: any(x.control == "v" for x in e))
    assert any(x.control == STATUS and x.value == 1.0 for x in evs)
    assert evs[-1].control == "v"
    assert dev._thread.name == "facepuppet-sim-flaky" and dev._thread.daemon
    dev.close()
    dev.close()
    assert dev.status == "closed"


def test_script_values_are_a_pure_function_of_time():
    s = load_script(ROOT / "mappings" / "sim_demo.toml")
    a, b = s.sample(1.25), s.sample(1.25)
    assert a == b
    names = [n for n, _, _ in a]
    assert names == ["fader1", "fader2", "fader3", "button1"]
    assert all(0.0 <= v <= 1.0 for _, v, _ in a)
    assert s.sample(0.0)[1][1] == pytest.approx(0.5)  # sine at phase 0
    assert dict((n, k) for n, _, k in a)["button1"] == "button"


def test_sim_device_emits_at_its_rate():
    q = EventQueue()
    dev = devices.open_device(f"sim://{ROOT / 'mappings' / 'sim_demo.toml'}", q)
    evs = collect(q, 0.5)
    dev.close()
    faders = [e for e in evs if e.control == "fader2"]
    assert 20 <= len(faders) <= 32  # 60 a second for half a second
    assert np.all(np.diff([e.t for e in faders]) > 0)


@pytest.mark.parametrize(
    "text, message",
    [
        ('version = 2\n[[control]]\nname = "a"', "version"),
        ("version = 1", "no controls"),
        ('version = 1\n[[control]]\nname = "a"\nwave = "wobble"', "unknown 'wobble'"),
        ('version = 1\n[[control]]\nname = "a"\nfreq = "fast"', "must be a number"),
        ('version = 1\n[[control]]\nname = "a"\nwave = "steps"', "steps need"),
        ('version = 1\n[[control]]\nwave = "sine"', "name: missing"),
    ],
)
def test_script_errors_name_the_file_and_key(tmp_path, text, message):
    p = tmp_path / "s.toml"
    p.write_text(text)
    with pytest.raises(DeviceError, match=message) as info:
        load_script(p)
    assert "s.toml" in str(info.value)


def test_replay_device_reproduces_a_log(tmp_path):
    log = tmp_path / "perf.jsonl"
    original = [ControlEvent("box", "f1", v, 100.0 + 0.02 * i) for i, v in enumerate(np.linspace(0, 1, 11))]
    log.write_text("".join(json.dumps(e.to_json()) + "\n" for e in original))
    assert read_log(log) == original
    q = EventQueue()
    dev = devices.open_device(f"replay://{log}", q)
    evs = collect(q, 2.0, lambda e: sum(x.control == "f1" for x in e) >= 11)
    dev.close()
    assert evs[0].control == STATUS
    evs = [e for e in evs if e.control != STATUS]
    assert [e.value for e in evs] == [e.value for e in original]
    gaps = np.diff([e.t for e in evs])
    assert np.all(gaps > 0.01) and np.all(gaps < 0.06)


def test_bad_log_line_names_file_and_line(tmp_path):
    log = tmp_path / "bad.jsonl"
    log.write_text('{"device": "a", "control": "b", "value": 1, "t": 0}\nnot json\n')
    with pytest.raises(DeviceError, match=r"bad\.jsonl:2"):
        read_log(log)


def test_keyboard_fader_box():
    q = EventQueue()
    dev = devices.open_device("keyboard://", q)
    dev.key(0, +1)
    evs = collect(q, 1.0, lambda e: sum(x.control == "fader1" for x in e) >= 10)
    dev.key(0, 0)
    dev.close()
    vals = [e.value for e in evs if e.control == "fader1"]
    assert len(vals) >= 10 and np.all(np.diff(vals) > 0)


def test_a_non_finite_value_survives_a_json_round_trip_flagged():
    import json
    import math

    from devices.events import ControlEvent

    for value in (float("nan"), float("inf"), float("-inf")):
        ev = ControlEvent("sim", "fader1", value, 1.5, "continuous")
        d = ev.to_json()
        text = json.dumps(d, allow_nan=False)  # strict JSON: no NaN literal
        back = ControlEvent.from_json(json.loads(text))
        assert d["value"] is None and d["nonfinite"] in ("nan", "inf", "-inf")
        assert (math.isnan(back.value) and math.isnan(value)) or back.value == value
        assert (back.device, back.control, back.t, back.kind) == ("sim", "fader1", 1.5, "continuous")
    assert "nonfinite" not in ControlEvent("sim", "a", 0.25, 0.0).to_json()
