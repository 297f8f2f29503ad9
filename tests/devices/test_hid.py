"""HID backend: the profiles decode real report layouts, the device reads through a transport fake placed below
hidapi (same open/read/close surface), disconnects on a read error and reconnects; profile files are checked."""

from __future__ import annotations

import queue
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from devices import hid_device
from devices.base import DeviceError, parse_spec
from devices.events import STATUS, ControlEvent, EventQueue
from devices.hid_report import (
    ProfileError,
    ReportDecoder,
    find_profile,
    load_profile,
    load_profiles,
    parse_profile,
    profile_for,
)

# ---- report builders, by the documented layouts --------------------------------------------------------------

DS4_BUTTONS = {  # (byte, bit) of each DS4 button in USB report 0x01
    "square": (5, 4), "cross": (5, 5), "circle": (5, 6), "triangle": (5, 7),
    "l1": (6, 0), "r1": (6, 1), "l2": (6, 2), "r2": (6, 3),
    "share": (6, 4), "options": (6, 5), "l3": (6, 6), "r3": (6, 7),
    "ps": (7, 0), "pad": (7, 1),
}  # fmt: skip


def ds4_report(
    lx=0x80,
    ly=0x80,
    rx=0x80,
    ry=0x80,
    hat=8,
    buttons=(),
    l2=0,
    r2=0,
    counter=0,
    stamp=0,
    gyro=(0, 0, 0),
    finger=(0, 0),
    touching=False,
) -> bytes:
    """A DualShock 4 USB input report 0x01 (64 bytes): report id, sticks, hat + buttons, counter, triggers,
    timestamp, temperature, gyro and accelerometer, touch data (the first finger at ``finger`` = (x, y))."""
    r = bytearray(64)
    r[0] = 0x01
    r[1:5] = bytes((lx, ly, rx, ry))
    r[5] = hat & 0x0F
    r[7] = (counter & 0x3F) << 2
    for b in buttons:
        byte, bit = DS4_BUTTONS[b]
        r[byte] |= 1 << bit
    r[8], r[9] = l2, r2
    r[10:12] = struct.pack("<H", stamp)
    r[12] = 0x1B
    r[13:19] = struct.pack("<3h", *gyro)
    r[19:25] = struct.pack("<3h", 250, 8100, 1700)
    r[30] = 0x1B  # battery / cable state
    r[33] = 1  # one touch packet
    x, y = finger
    r[35] = 0x05 if touching else 0x85  # bit 7 set: not touching; bits 0-6: tracking id 5
    r[36] = x & 0xFF
    r[37] = ((x >> 8) & 0x0F) | ((y & 0x0F) << 4)
    r[38] = y >> 4
    r[39] = 0x80  # second finger: not touching
    return bytes(r)


def glove_report(*values: int, report_id: int = 3) -> bytes:
    """An Arduino Joystick Library report: id 3, then X, Y, Z, Rx, Ry as int16 little-endian."""
    return bytes([report_id]) + struct.pack("<5h", *values)


def as_dict(readings) -> dict[str, float]:
    return {r.control: r.value for r in readings}


@pytest.fixture(scope="module")
def profiles():
    return load_profiles()


# ---- the DualShock 4 profile ---------------------------------------------------------------------------------


def test_builtin_profiles_load_and_match(profiles):
    assert {"dualshock4", "arduino_glove"} <= set(profiles)
    for pid in (0x05C4, 0x09CC):
        assert profile_for(0x054C, pid, profiles).name == "dualshock4"
    assert profile_for(0x2341, 0x8036, profiles) is None
    assert find_profile("arduino_glove", profiles) is profiles["arduino_glove"]
    for p in profiles.values():
        assert p.source and p.confidence


def test_ds4_first_report_reports_every_control_at_rest(profiles):
    dec = ReportDecoder(profiles["dualshock4"])
    values = as_dict(dec.decode(ds4_report()))
    assert set(values) == set(profiles["dualshock4"].controls())
    for stick in ("leftx", "lefty", "rightx", "righty"):
        assert values[stick] == pytest.approx(128 / 255 * 2 - 1)  # 0x80 is a hair right of centre
    assert values["hatx"] == values["haty"] == 0.0
    for b in ("a", "b", "x", "y", "guide", "touchpad", "touch", "l2click"):
        assert values[b] == 0.0
    assert values["lefttrigger"] == values["righttrigger"] == 0.0


def test_ds4_sticks_triggers_and_buttons(profiles):
    dec = ReportDecoder(profiles["dualshock4"])
    dec.decode(ds4_report())
    got = dec.decode(ds4_report(lx=0, ly=255, r2=255, l2=51, buttons=("cross", "r1", "ps")))
    values = as_dict(got)
    assert values == {
        "leftx": -1.0,
        "lefty": 1.0,  # 255 = stick pulled down: y is positive down
        "a": 1.0,  # cross
        "rightshoulder": 1.0,
        "guide": 1.0,
        "lefttrigger": pytest.approx(0.2),
        "righttrigger": 1.0,
    }
    kinds = {r.control: r.kind for r in got}
    assert kinds["a"] == "button" and kinds["leftx"] == "continuous" and kinds["righttrigger"] == "continuous"
    # every button lands on its own name
    names = {"square": "x", "circle": "b", "triangle": "y", "l1": "leftshoulder", "l2": "l2click", "r2": "r2click",
             "share": "back", "options": "start", "l3": "leftstick", "r3": "rightstick", "pad": "touchpad"}  # fmt: skip
    for button, control in names.items():
        dec.reset()
        assert as_dict(dec.decode(ds4_report(buttons=(button,))))[control] == 1.0, button


def test_ds4_changes_only(profiles):
    dec = ReportDecoder(profiles["dualshock4"])
    dec.decode(ds4_report())
    assert dec.decode(ds4_report()) == []
    # the report counter, timestamp and motion sensors change in every report: they are not decoded
    assert dec.decode(ds4_report(counter=17, stamp=0x1234, gyro=(-3, 12, 700))) == []
    assert as_dict(dec.decode(ds4_report(rx=200))) == {"rightx": pytest.approx(200 / 255 * 2 - 1)}
    assert dec.decode(ds4_report(rx=200)) == []
    dec.reset()
    assert len(dec.decode(ds4_report(rx=200))) == len(profiles["dualshock4"].controls())


@pytest.mark.parametrize(
    "hat, xy",
    [(0, (0, -1)), (1, (1, -1)), (2, (1, 0)), (3, (1, 1)), (4, (0, 1)), (5, (-1, 1)), (6, (-1, 0)), (7, (-1, -1))],
)
def test_ds4_hat_directions(profiles, hat, xy):
    dec = ReportDecoder(profiles["dualshock4"])
    dec.decode(ds4_report())
    values = as_dict(dec.decode(ds4_report(hat=hat, buttons=("triangle",))))
    assert (values.get("hatx", 0.0), values.get("haty", 0.0)) == xy
    assert values["y"] == 1.0  # the buttons sharing the hat's byte are unaffected by it
    released = as_dict(dec.decode(ds4_report(hat=8, buttons=("triangle",))))
    assert (released.get("hatx", 0.0), released.get("haty", 0.0)) == (0.0, 0.0)
    dec.decode(ds4_report(hat=hat))
    back = as_dict(dec.decode(ds4_report(hat=15)))  # any value past 7 is the null state too
    assert (back.get("hatx", xy[0]), back.get("haty", xy[1])) == (0.0, 0.0)


def test_ds4_touchpad(profiles):
    dec = ReportDecoder(profiles["dualshock4"])
    dec.decode(ds4_report())
    values = as_dict(dec.decode(ds4_report(finger=(1000, 500), touching=True)))
    assert values == {"touch": 1.0, "touchx": pytest.approx(1000 / 1919), "touchy": pytest.approx(500 / 941)}
    values = as_dict(dec.decode(ds4_report(finger=(1919, 941), touching=True)))
    assert values == {"touchx": 1.0, "touchy": 1.0}
    assert as_dict(dec.decode(ds4_report(finger=(1919, 941)))) == {"touch": 0.0}  # lifted where it was


def test_report_id_handling(profiles):
    dec = ReportDecoder(profiles["dualshock4"])
    assert dec.decode(b"") == []
    bt = bytearray(ds4_report(lx=0))
    bt[0] = 0x11  # a report id the profile does not describe (the Bluetooth report)
    assert dec.decode(bytes(bt)) == []
    assert dec.decode(ds4_report()[:20]) == []  # too short for report 0x01
    assert dec.dropped == 2
    assert as_dict(dec.decode(ds4_report(lx=0)))["leftx"] == -1.0


# ---- the glove profile ---------------------------------------------------------------------------------------


def test_glove_decodes_five_int16_axes(profiles):
    dec = ReportDecoder(profiles["arduino_glove"])
    got = dec.decode(glove_report(-32767, 0, 32767, 16384, -16384))
    assert [r.control for r in got] == ["thumb", "index", "middle", "ring", "pinky"]
    values = as_dict(got)
    assert values["thumb"] == 0.0 and values["middle"] == 1.0
    assert values["index"] == pytest.approx(0.5)
    assert values["ring"] == pytest.approx((16384 + 32767) / 65534)
    assert values["pinky"] == pytest.approx((-16384 + 32767) / 65534)
    assert all(r.kind == "continuous" for r in got)
    assert dec.decode(glove_report(-32767, 0, 32767, 16384, -16384)) == []
    assert as_dict(dec.decode(glove_report(-32767, 1000, 32767, 16384, -16384))) == {
        "index": pytest.approx(33767 / 65534)
    }
    # a keyboard or mouse report from the same board (report id 1 or 2) is not the glove's
    assert dec.decode(glove_report(1, 2, 3, 4, 5, report_id=1)) == []
    assert dec.decode(glove_report(1, 2, 3, 4, 5)[:9]) == []


def test_unnumbered_reports_bit_fields_signed_and_invert():
    profile = parse_profile(
        {
            "name": "bits",
            "reports": [
                {
                    "fields": [
                        {"name": "fader", "kind": "fader", "byte": 0},
                        {"name": "tilt", "kind": "axis", "byte": 1, "bit": 4, "bits": 12, "signed": True},
                        {"name": "push", "kind": "button", "bit_offset": 24, "invert": True},
                        {
                            "name": "bend",
                            "kind": "flex",
                            "byte": 4,
                            "bits": 10,
                            "logical_max": 1000,
                            "invert": True,
                        },
                        {"name": "pov", "kind": "hat", "byte": 6, "logical_min": 1, "logical_max": 8},
                    ]
                }
            ],
        }
    )
    assert not profile.numbered
    dec = ReportDecoder(profile)

    def report(fader, tilt, push, bend, pov):
        word = (tilt & 0xFFF) << 4
        return bytes([fader, word & 0xFF, word >> 8, push, bend & 0xFF, bend >> 8, pov])

    values = as_dict(dec.decode(report(255, -2048, 1, 1000, 0)))
    assert values == {"fader": 1.0, "tilt": -1.0, "push": 0.0, "bend": 0.0, "povx": 0.0, "povy": 0.0}
    values = as_dict(dec.decode(report(0, 2047, 0, 1023, 3)))  # beyond logical_max: clamped
    assert values == {"fader": 0.0, "tilt": 1.0, "push": 1.0, "bend": 0.0, "povx": 1.0, "povy": 0.0}
    assert as_dict(dec.decode(report(0, 0, 0, 250, 1))) == {
        "tilt": pytest.approx(2048 / 4095 * 2 - 1),
        "bend": 0.75,
        "povx": 0.0,
        "povy": -1.0,
    }


# ---- profile files -------------------------------------------------------------------------------------------

GOOD = """
name = "pad"
vendor_id = 0x1234
product_ids = [0x0001]
[[reports]]
id = 1
length = 4
[[reports.fields]]
name = "lx"
kind = "axis"
byte = 1
[[reports.fields]]
name = "go"
kind = "button"
byte = 2
bit = 0
"""


@pytest.mark.parametrize(
    "old, new, needles",
    [
        ('kind = "axis"', 'kind = "axis"\nbitz = 8', ["bitz", "unknown key"]),
        ('kind = "axis"', 'kind = "slider"', ["reports[0].fields[0]", "'lx'", "kind", "axis, trigger"]),
        ("byte = 1", "byte = 2", ["'go'", "overlaps 'lx'"]),
        ("byte = 1", "byte = 0", ["byte", "report id"]),
        ("byte = 1", "byte = 4", ["byte", "beyond the report's length of 4 bytes"]),
        ("byte = 1", "bit = 0", ["byte", "missing"]),
        ('kind = "axis"', 'kind = "axis"\nlogical_max = 300', ["logical_max", "unsigned 8-bit", "0..255"]),
        ('kind = "axis"', 'kind = "axis"\nbits = 40', ["bits", "1 to 32"]),
        ('kind = "axis"', 'kind = "axis"\nsigned = 1', ["signed", "true or false"]),
        ('name = "go"', 'name = "lx"', ["control 'lx'", "also made by"]),
        ("vendor_id = 0x1234", "", ["vendor_id", "missing"]),
        ("length = 4", "length = 4\nid = 2", ["not valid TOML"]),
    ],
)
def test_profile_errors_name_the_file_the_key_and_a_fix(tmp_path, old, new, needles):
    path = tmp_path / "broken_pad.toml"
    assert old in GOOD
    path.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(ProfileError) as err:
        load_profile(path)
    message = str(err.value)
    assert message.startswith("broken_pad.toml")
    for needle in needles:
        assert needle in message, message


def test_profile_errors_across_reports(tmp_path):
    two = GOOD + '\n[[reports]]\nid = 1\n[[reports.fields]]\nname = "b"\nkind = "button"\nbyte = 1\n'
    path = tmp_path / "twice.toml"
    path.write_text(two)
    with pytest.raises(ProfileError, match=r"twice\.toml: reports\[1\]\.id: report id 0x01 is defined twice"):
        load_profile(path)
    path.write_text(two.replace('id = 1\n[[reports.fields]]\nname = "b"', '[[reports.fields]]\nname = "b"'))
    with pytest.raises(ProfileError, match=r"reports\[1\]\.id: missing while other reports have ids"):
        load_profile(path)
    with pytest.raises(ProfileError, match="cannot read"):
        load_profile(tmp_path / "absent.toml")
    with pytest.raises(ProfileError, match="no HID profile named 'nope'; known: .*dualshock4"):
        find_profile("nope")
    path.write_text(GOOD)
    assert find_profile(str(path)).name == "pad"
    path.write_text(GOOD.replace("id = 1\n", ""))  # no report id: byte 0 is data, and that is valid
    assert not load_profile(path).numbered


# ---- the device, through a transport fake below hidapi -------------------------------------------------------

_ERROR = object()


class FakeHid:
    """Stands where hidapi's ``hid.device`` stands: open / open_path / read(max_length, timeout_ms) / close,
    plus ``enumerate``. Reports are fed as bytes; ``unplug`` makes the next read fail as hidapi's does."""

    def __init__(self, vendor_id: int, product_id: int, path: bytes = b"usb-3.1:1.0") -> None:
        self.vendor_id, self.product_id, self.path = vendor_id, product_id, path
        self.present = threading.Event()
        self.present.set()
        self.reports: queue.Queue = queue.Queue()
        self.is_open = False
        self.opens = 0
        self.max_lengths: list[int] = []

    def open(self, vendor_id: int = 0, product_id: int = 0, serial_number: str | None = None) -> None:
        if not self.present.is_set() or (vendor_id, product_id) != (self.vendor_id, self.product_id):
            raise OSError("open failed")
        self.is_open, self.opens = True, self.opens + 1

    def open_path(self, path: bytes) -> None:
        if not self.present.is_set() or path != self.path:
            raise OSError("open failed")
        self.is_open, self.opens = True, self.opens + 1

    def read(self, max_length: int, timeout_ms: int = 0) -> list[int]:
        if not self.is_open:
            raise ValueError("not open")
        self.max_lengths.append(max_length)
        try:
            data = self.reports.get(timeout=timeout_ms / 1000)
        except queue.Empty:
            return []
        if data is _ERROR:
            raise OSError("read error")
        return list(data[:max_length])

    def close(self) -> None:
        self.is_open = False

    def enumerate(self, vendor_id: int = 0, product_id: int = 0) -> list[dict]:
        if not self.present.is_set():
            return []
        return [{"path": self.path, "vendor_id": self.vendor_id, "product_id": self.product_id}]

    def feed(self, report: bytes) -> None:
        self.reports.put(report)

    def unplug(self) -> None:
        self.present.clear()
        self.reports.put(_ERROR)

    def plug(self) -> None:
        self.present.set()


def wait_for(events: EventQueue, pred, timeout: float = 3.0) -> list[ControlEvent]:
    """The events up to and including the first that matches ``pred``."""
    seen: list[ControlEvent] = []
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        e = events.get(timeout=left)
        if e is None:
            break
        seen.append(e)
        if pred(e):
            return seen
    raise AssertionError(f"no matching event within {timeout} s; got {seen}")


def status(value: float):
    return lambda e: e.control == STATUS and e.value == value


@pytest.fixture
def opened():
    devices = []
    yield devices
    for d in devices:
        d.close()


def test_device_reads_reports_disconnects_and_reconnects(opened):
    events, fake = EventQueue(), FakeHid(0x054C, 0x09CC)
    dev = hid_device.open_device(parse_spec("hid://054c:09cc"), events, transport=fake)
    assert dev.profile.name == "dualshock4"
    dev.reconnect_interval = 0.02
    opened.append(dev.open())
    assert events.get(1.0).control == STATUS
    fake.feed(ds4_report())
    fake.feed(ds4_report(lx=0, buttons=("cross",)))
    seen = wait_for(events, lambda e: e.control == "a" and e.value == 1.0)
    assert {e.device for e in seen} == {"hid:054c:09cc"}
    assert [(e.control, e.value) for e in seen[-2:]] == [("leftx", -1.0), ("a", 1.0)]
    assert seen[-1].kind == "button"
    assert min(fake.max_lengths) >= 64

    fake.unplug()
    wait_for(events, status(0.0))
    assert dev.status == "disconnected" and "read error" in dev.error
    time.sleep(0.1)  # it keeps trying while the device is away
    assert dev.status == "disconnected" and fake.opens == 1

    fake.plug()
    wait_for(events, status(1.0))
    assert fake.opens == 2
    fake.feed(ds4_report(lx=0, buttons=("cross",)))
    again = wait_for(events, lambda e: e.control == "touchy")  # after a reconnect, every control again
    assert {e.control for e in again} == set(dev.profile.controls())
    assert {e.control: e.value for e in again}["a"] == 1.0
    dev.close()
    assert dev.status == "closed" and not fake.is_open


def test_device_by_path_finds_its_profile_and_by_profile_name(opened):
    events, fake = EventQueue(), FakeHid(0x054C, 0x05C4)
    dev = hid_device.open_device(parse_spec("hid://usb-3.1:1.0"), events, transport=fake)
    assert dev.path == b"usb-3.1:1.0" and dev.profile is None
    opened.append(dev.open())
    assert dev.profile.name == "dualshock4"
    fake.feed(ds4_report(ry=0))
    assert wait_for(events, lambda e: e.control == "righty")[-1].value == -1.0

    events, glove = EventQueue(), FakeHid(0x2341, 0x8036)
    dev = hid_device.open_device(parse_spec("hid://2341:8036?profile=arduino_glove"), events, transport=glove)
    opened.append(dev.open())
    glove.feed(glove_report(-32767, -32767, -32767, -32767, -32767))
    glove.feed(glove_report(-32767, 32767, -32767, -32767, -32767))
    seen = wait_for(events, lambda e: e.control == "index" and e.value == 1.0)
    assert [e.control for e in seen if e.control != STATUS] == [
        "thumb",
        "index",
        "middle",
        "ring",
        "pinky",
        "index",
    ]


def test_device_errors(opened):
    with pytest.raises(DeviceError, match=r"no HID profile for 1234:5678; choose one with \?profile="):
        hid_device.open_device(parse_spec("hid://1234:5678"), EventQueue(), transport=FakeHid(0x1234, 0x5678))
    with pytest.raises(DeviceError, match="hid://VID:PID"):
        hid_device.open_device(parse_spec("hid://"), EventQueue(), transport=FakeHid(1, 2))
    fake = FakeHid(0x054C, 0x09CC)
    fake.present.clear()
    dev = hid_device.open_device(parse_spec("hid://054c:09cc"), EventQueue(), transport=fake)
    with pytest.raises(DeviceError, match="cannot open HID device 054c:09cc: open failed; is it plugged in"):
        dev.open()
    # without waiting, it connects when the device appears
    events = EventQueue()
    dev = hid_device.open_device(parse_spec("hid://054c:09cc"), events, transport=fake)
    dev.reconnect_interval = 0.02
    opened.append(dev.open(wait=False))
    time.sleep(0.05)
    assert dev.status == "connecting"
    fake.plug()
    wait_for(events, status(1.0))
    fake.feed(ds4_report(l2=255))
    assert wait_for(events, lambda e: e.control == "lefttrigger")[-1].value == 1.0


def test_enumerate_devices_with_the_real_hidapi():
    hid = pytest.importorskip("hid")
    entries = hid.enumerate()
    infos = hid_device.enumerate_devices()
    assert len(infos) == len(entries)
    if not entries:
        assert infos == []
    for info in infos:
        assert info.scheme == "hid" and info.spec.startswith("hid://")


def test_enumerate_devices_specs_and_profiles():
    ds4 = {"vendor_id": 0x054C, "product_id": 0x09CC, "manufacturer_string": "Sony Interactive Entertainment"}
    entries = [
        {**ds4, "path": b"usb-1:1.0", "product_string": "Wireless Controller"},
        {**ds4, "path": b"usb-2:1.0", "product_string": "Wireless Controller"},
        {"vendor_id": 0x2341, "product_id": 0x8036, "path": b"usb-3:1.2", "product_string": "Arduino Leonardo"},
    ]
    infos = hid_device.enumerate_devices(lambda: entries)
    assert [i.spec for i in infos] == ["hid://usb-1:1.0", "hid://usb-2:1.0", "hid://2341:8036"]
    assert [i.profile for i in infos] == ["dualshock4", "dualshock4", None]
    assert "Wireless Controller [054c:09cc]" in infos[0].description
    assert "no profile: add ?profile=NAME" in infos[2].description
    assert parse_spec(infos[0].spec).target == "usb-1:1.0"  # the spec opens that path


def test_the_pure_modules_do_not_import_hidapi():
    code = "import sys, devices.hid_report, devices.hid_device; assert 'hid' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parents[2])


def test_the_real_hidapi_transport_reports_a_missing_device():
    hid = pytest.importorskip("hid")
    if hid.enumerate(0x054C, 0x09CC):
        pytest.skip("a DualShock 4 is connected")
    dev = hid_device.open_device(parse_spec("hid://054c:09cc"), EventQueue())
    assert isinstance(dev.transport, hid_device.HidapiTransport)
    with pytest.raises(DeviceError, match="cannot open HID device 054c:09cc"):
        dev.open()
    assert dev.status == "closed"
