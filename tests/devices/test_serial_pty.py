"""The serial driver over a real pseudo-terminal pair: the test writes on the master side, the driver reads the
slave side through pyserial, as it would an Arduino's port.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from pathlib import Path

import pytest

if sys.platform == "win32":  # pragma: no cover
    pytest.skip("pseudo-terminals are POSIX", allow_module_level=True)

import pty
import tty

import devices
from devices import STATUS, DeviceError, EventQueue
from devices.serial_device import SerialDevice, calibrate, enumerate_devices
from devices.serial_parse import Calibration, Calibrator, ControlRange

OFFSET = 1000.0


def clock() -> float:
    """The injected clock: monotonic, but visibly not time.monotonic itself."""
    return time.monotonic() + OFFSET


class Pty:
    """A pseudo-terminal pair; the test keeps the slave open too, so that what it writes waits for the driver."""

    def __init__(self) -> None:
        self.master, self.slave = pty.openpty()
        tty.setraw(self.master)
        self.path = os.ttyname(self.slave)

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def close(self) -> None:
        """Close both sides (once): the driver's reads then fail, as when a USB cable is pulled."""
        for fd in (self.master, self.slave):
            if fd >= 0:
                os.close(fd)
        self.master = self.slave = -1


@pytest.fixture
def pty_pair():
    p = Pty()
    yield p
    p.close()


@pytest.fixture
def opened():
    """Open devices through devices.open_device and close them all at the end of the test."""
    devs = []

    def _open(spec, events, **kw):
        dev = devices.open_device(spec, events, clock, **kw)
        devs.append(dev)
        return dev

    yield _open
    for dev in devs:
        dev.close()


def collect(events: EventQueue, until, timeout: float = 3.0, poke=None) -> list:
    """Events until ``until(event)`` holds (inclusive); ``poke()`` is called every 20 ms while waiting."""
    got = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if poke is not None:
            poke()
        e = events.get(timeout=0.02)
        while e is not None:
            got.append(e)
            if until(e):
                return got
            e = events.get(timeout=0)
    raise AssertionError(f"timed out; got {got[-10:]}")


def values(got) -> dict[str, float]:
    return {e.control: e.value for e in got if e.control != STATUS}


def test_values_arrive_normalised_and_stamped(pty_pair, opened):
    events = EventQueue()
    spec = "serial://" + pty_pair.path + "?baud=115200&channels=flex1..flex3"
    dev = opened(spec, events)
    assert isinstance(dev, SerialDevice) and dev.status == "open" and dev.name == pty_pair.path
    status = events.get(timeout=1)
    assert (status.control, status.value, status.kind) == (STATUS, 1.0, "status")
    t0 = clock()
    pty_pair.write(b"23,300\n0,511.5,1023\r\n")  # the first (half) line is skipped
    got = collect(events, lambda e: e.control == "flex3")
    assert [(e.control, e.kind) for e in got] == [
        ("flex1", "continuous"),
        ("flex2", "continuous"),
        ("flex3", "continuous"),
    ]
    assert values(got) == pytest.approx({"flex1": 0.0, "flex2": 0.5, "flex3": 1.0})
    assert all(e.device == pty_pair.path for e in got)
    assert t0 <= got[0].t <= clock() and len({e.t for e in got}) == 1
    assert dev.parser.lines_ok == 1 and dev.parser.bytes_dropped == len(b"23,300\n")


def test_garbage_and_half_lines_resynchronise(pty_pair, opened):
    events = EventQueue()
    dev = opened("serial://" + pty_pair.path + "?channels=a,b&range=0:100", events)
    pty_pair.write(b"7,8\n1,2\n\xff\xfe\x00junk\n1,2,3\n")
    pty_pair.write(b"9" * 3000)  # overlong, no newline
    pty_pair.write(b"9\n50,25")
    pty_pair.write(b"\nthumb=3\n" + b"100,0\n")
    got = collect(events, lambda e: e.control == "b" and e.value == 0.0)
    assert [(e.control, e.value) for e in got if e.control != STATUS] == [
        ("a", 0.01),
        ("b", 0.02),
        ("a", 0.5),
        ("b", 0.25),
        ("a", 1.0),
        ("b", 0.0),
    ]
    assert dev.parser.lines_bad == 3  # junk, the wrong field count, the overlong line
    assert dev.parser.fields_ignored == 1  # thumb=3 is not a channel: ignored, the line itself is fine
    assert "overlong" in dev.parser.last_bad


def test_calibration_file_and_default_range(pty_pair, opened, tmp_path):
    cal = tmp_path / "glove.toml"
    Calibration({"flex1": ControlRange(200.0, 800.0), "flex2": ControlRange(100.0, 300.0, invert=True)}).save(cal)
    events = EventQueue()
    opened(f"serial://{pty_pair.path}?channels=flex1..flex3&calibration={cal}&range=0:4095", events)
    pty_pair.write(b"\n500,150,4095\n")
    got = collect(events, lambda e: e.control == "flex3")
    assert values(got) == pytest.approx({"flex1": 0.5, "flex2": 0.75, "flex3": 1.0})


def test_bad_parameters_and_missing_ports_are_device_errors(tmp_path):
    events = EventQueue()
    for spec, message in [
        (f"serial://{tmp_path}/ttyNOPE", "no such port"),
        ("serial://loop?channels=a,a", "channels:"),
        ("serial://loop?range=9:1", "range:"),
        ("serial://loop?baud=fast", "baud='fast' is not an integer"),
        (f"serial://loop?calibration={tmp_path}/none.toml", "no such calibration file"),
    ]:
        with pytest.raises(DeviceError, match=message):
            devices.open_device(spec, events)


@pytest.fixture
def fast_reconnect(monkeypatch):
    """Retry a missing port every 50 ms instead of every 0.5 s, to keep the tests fast."""
    monkeypatch.setattr(SerialDevice, "reconnect_interval", 0.05)


def test_close_the_pty_disconnects_and_values_resume_when_it_is_back(tmp_path, opened, fast_reconnect):
    first = Pty()
    link = tmp_path / "ttyGLOVE"
    link.symlink_to(first.path)
    events = EventQueue()
    dev = opened(f"serial://{link}?baud=115200&channels=x,y", events)
    first.write(b"\n10,20\n")
    got = collect(events, lambda e: e.control == "y")
    assert values(got) == pytest.approx({"x": 10 / 1023, "y": 20 / 1023})

    first.close()  # the cable is pulled
    got = collect(events, lambda e: e.control == STATUS)
    assert (got[-1].value, got[-1].kind) == (0.0, "status")
    assert dev.status == "disconnected" and dev.error

    second = Pty()  # plugged in again: a new pty, the same path
    try:
        tmp_link = tmp_path / "ttyGLOVE.new"
        tmp_link.symlink_to(second.path)
        tmp_link.replace(link)
        got = collect(events, lambda e: e.control == "y", poke=lambda: second.write(b"1023,0\n"))
        statuses = [e.value for e in got if e.control == STATUS]
        assert statuses == [1.0]
        assert values(got) == pytest.approx({"x": 1.0, "y": 0.0})
        assert dev.status == "open" and dev.error is None
    finally:
        dev.close()
        second.close()


def test_without_wait_connects_when_the_port_appears(tmp_path, opened, fast_reconnect):
    link = tmp_path / "ttyLATE"
    events = EventQueue()
    dev = opened(f"serial://{link}", events, wait=False)
    time.sleep(0.1)
    assert dev.status in ("connecting", "disconnected") and "no such port" in (dev.error or "")
    p = Pty()
    try:
        link.symlink_to(p.path)
        got = collect(events, lambda e: e.control == "a0", poke=lambda: p.write(b"512\n"))
        assert got[-1].value == pytest.approx(512 / 1023)
    finally:
        dev.close()
        p.close()


def test_close_is_prompt_and_stops_the_thread(pty_pair, opened):
    events = EventQueue()
    dev = opened("serial://" + pty_pair.path, events)
    thread = dev._thread
    assert thread is not None and thread.daemon and thread.name.startswith("facepuppet-serial-")
    t0 = time.monotonic()
    dev.close()
    assert time.monotonic() - t0 < 0.5
    assert not thread.is_alive() and dev.status == "closed"
    dev.close()  # twice is fine


def test_loopback_url(opened):
    events = EventQueue()
    dev = opened("serial://loop?channels=a,b", events)
    assert dev.name == "loop"
    dev.write(b"junk\n1,2\n")
    got = collect(events, lambda e: e.control == "b")
    assert values(got) == pytest.approx({"a": 1 / 1023, "b": 2 / 1023})


def test_a_fast_stream_arrives_whole(pty_pair, opened):
    events = EventQueue()
    dev = opened("serial://" + pty_pair.path + "?channels=flex1..flex5", events)
    n = 3000
    data = b"\n" + b"".join(b"%d,1,2,3,4\n" % (i % 1024) for i in range(n))

    def writer():
        for i in range(0, len(data), 997):  # chunks that split lines anywhere
            pty_pair.write(data[i : i + 997])

    last = [0]

    def all_in(e) -> bool:
        last[0] += e.control == "flex5"
        return last[0] == n

    threading.Thread(target=writer, daemon=True).start()
    got = collect(events, all_in, timeout=10)
    flex1 = [e.value for e in got if e.control == "flex1"]
    assert flex1 == pytest.approx([(i % 1024) / 1023 for i in range(n)])
    assert dev.parser.lines_ok == n and dev.parser.lines_bad == 0


def test_calibrate_watches_the_raw_ranges(pty_pair):
    stop = threading.Event()

    def sensor():  # flex1 sweeps 200..800, flex2 sweeps the other way, flex3 is dead
        i = 0
        while not stop.is_set():
            x = i % 61
            pty_pair.write(b"%d,%d,512\n" % (200 + 10 * x, 900 - 10 * x))
            i += 1
            time.sleep(0.002)

    thread = threading.Thread(target=sensor, daemon=True)
    thread.start()
    seen = []
    calibrator = Calibrator()
    try:
        cal = calibrate(
            f"serial://{pty_pair.path}?channels=flex1..flex3",
            0.6,
            lambda elapsed, c: seen.append((elapsed, dict(c.ranges))),
            calibrator=calibrator,
            margin=0.0,
        )
    finally:
        stop.set()
        thread.join()
    assert cal.controls == {"flex1": ControlRange(200.0, 800.0), "flex2": ControlRange(300.0, 900.0)}
    assert calibrator.unmoved() == ["flex3"]
    assert cal.device.startswith("serial://")
    assert len(seen) >= 3 and seen[0][0] < seen[-1][0] <= 0.6


def test_calibrate_stops_early_and_reports_silence(pty_pair):
    t0 = time.monotonic()
    with pytest.raises(DeviceError, match="no readings"):
        calibrate("serial://" + pty_pair.path, 5.0, lambda elapsed, c: elapsed > 0.1)
    assert time.monotonic() - t0 < 2.0


def test_enumerate_devices_formats_specs(monkeypatch):
    from serial.tools import list_ports_common

    fake = list_ports_common.ListPortInfo("/dev/ttyACM0", skip_link_detection=True)
    fake.description, fake.hwid = "Arduino Leonardo", "USB VID:PID=2341:8036"
    monkeypatch.setattr("serial.tools.list_ports.comports", lambda: [fake])
    (info,) = enumerate_devices()
    assert info.scheme == "serial" and info.spec == "serial:///dev/ttyACM0?baud=115200"
    assert "Arduino Leonardo" in info.description and "2341:8036" in info.description
    assert devices.parse_spec(info.spec).target == "/dev/ttyACM0"
    assert Path(devices.parse_spec(info.spec).target).name == "ttyACM0"
