"""The serial backend: sensors on a serial port (an Arduino data glove, potentiometers) through pyserial.

A spec names the port and how to read it::

    serial:///dev/ttyACM0?baud=115200&channels=flex1..flex5&calibration=glove.toml&range=0:1023
    serial://COM3?baud=9600
    serial://loop                     (pyserial's loop:// loopback, for tests: what is written is read back)

``channels`` names the fields of numeric lines (else ``a0``, ``a1``, ...), ``calibration`` a calibration file
(:class:`~devices.serial_parse.Calibration`), ``range`` the raw range of controls it does not list (default
``0:1023``, the Arduino's 10-bit ADC); every value is normalised to 0..1 and clipped. ``name`` renames the
device. The line protocol is in :mod:`devices.serial_parse`.
"""

from __future__ import annotations

import contextlib
import errno
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from urllib.parse import quote

import serial
from serial.tools import list_ports

from devices.base import Device, DeviceDisconnected, DeviceError, DeviceInfo, DeviceSpec, parse_spec
from devices.events import STATUS, Clock, ControlEvent, EventQueue

from .serial_parse import (
    Calibration,
    CalibrationError,
    Calibrator,
    ControlRange,
    LineParser,
    ParserStats,
    parse_channels,
    parse_range,
)

try:  # a hung-up tty can raise termios.error, which is not an OSError
    import termios

    _PORT_ERRORS: tuple[type[BaseException], ...] = (serial.SerialException, OSError, termios.error)
except ImportError:  # pragma: no cover - Windows
    _PORT_ERRORS = (serial.SerialException, OSError)

__all__ = ["SerialDevice", "calibrate", "enumerate_devices", "open_device"]

DEFAULT_BAUD = 115200
DEFAULT_RANGE = (0.0, 1023.0)


class SerialDevice(Device):
    """A serial port read line by line: each good line's values become events stamped at their arrival.

    With ``raw`` the events carry the raw numbers, uncalibrated (what :func:`calibrate` watches).
    """

    scheme = "serial"
    read_timeout = 0.1
    """Seconds one read waits for a byte, so that a vanished port is noticed even when the sender is silent."""

    def __init__(self, spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic, raw: bool = False):
        super().__init__(spec, events, clock, name=spec.param("name") or None)
        if not spec.target:
            raise DeviceError(
                f"{spec.text}: name the port, e.g. serial:///dev/ttyACM0 (facepuppet devices lists them)"
            )
        self.loopback = spec.target == "loop"
        self.port_name = "loop://" if self.loopback else spec.target
        self.baud = spec.int_param("baud", DEFAULT_BAUD)
        if self.baud <= 0:
            raise DeviceError(f"{spec.text}: baud={self.baud} must be positive")
        channels = spec.param("channels")
        try:
            self.channels = parse_channels(channels) if channels else None
        except ValueError as exc:
            raise DeviceError(f"{spec.text}: channels: {exc}") from None
        range_text = spec.param("range")
        try:
            self.default_range = ControlRange(*(parse_range(range_text) if range_text else DEFAULT_RANGE))
        except ValueError as exc:
            raise DeviceError(f"{spec.text}: range: {exc}") from None
        self.raw = raw
        cal_path = spec.param("calibration")
        self.calibration_path = Path(cal_path) if cal_path else None
        self.calibration = Calibration.load(self.calibration_path) if cal_path and not raw else Calibration()
        self.parser = LineParser(self.channels)
        self._port: serial.SerialBase | None = None
        self._port_lock = threading.Lock()

    # ---- the driver ----------------------------------------------------------------------------------------
    def _connect(self) -> None:
        try:
            if self.loopback:
                port = serial.serial_for_url("loop://", baudrate=self.baud, timeout=self.read_timeout)
            else:
                port = serial.Serial(self.port_name, self.baud, timeout=self.read_timeout, exclusive=True)
        except (*_PORT_ERRORS, ValueError) as exc:
            raise DeviceError(self._open_error(exc)) from None
        with self._port_lock:
            self._port = port
        self.parser.reset(skip_first=True)

    def _open_error(self, exc: BaseException) -> str:
        code = getattr(exc, "errno", None)
        if code == errno.ENOENT:
            why = "no such port (not plugged in? facepuppet devices lists the serial ports)"
        elif code in (errno.EACCES, errno.EPERM):
            why = "permission denied (on Linux, add yourself to the dialout group and log in again)"
        elif "exclusively lock" in str(exc):
            why = "in use by another program (a serial monitor?)"
        else:
            why = str(exc)
        return f"{self.spec.text}: cannot open {self.port_name}: {why}"

    def _read(self) -> list[ControlEvent] | None:
        port = self._port
        if port is None:
            raise DeviceDisconnected(f"{self.port_name}: not open")
        try:
            data = port.read(port.in_waiting or 1)
        except _PORT_ERRORS as exc:
            raise DeviceDisconnected(f"{self.port_name}: {exc}") from None
        if not data:
            if self.port_name.startswith("/") and not os.path.exists(self.port_name):
                raise DeviceDisconnected(f"{self.port_name} is gone")
            return None
        t = self.clock()
        readings = self.parser.feed(data)
        if not readings:
            return None
        name = self.name
        if self.raw:
            return [ControlEvent(name, c, v, t) for reading in readings for c, v in reading]
        normalise, default = self.calibration.normalise, self.default_range
        return [ControlEvent(name, c, normalise(c, v, default), t) for reading in readings for c, v in reading]

    def _disconnect(self) -> None:
        with self._port_lock:
            port, self._port = self._port, None
            if port is not None:
                with contextlib.suppress(Exception):  # closing a dead port must not raise
                    port.close()

    def _interrupt(self) -> None:
        with self._port_lock:
            if self._port is not None:
                with contextlib.suppress(Exception):  # the port may be dying under us
                    self._port.cancel_read()

    # ---- public --------------------------------------------------------------------------------------------
    @property
    def stats(self) -> ParserStats:
        """The line parser's counters (good and bad lines, bytes dropped, the last bad line), for the status."""
        return self.parser.stats

    def write(self, data: bytes) -> None:
        """Send bytes to the device (a command to the sketch; on ``serial://loop`` they are read back)."""
        port = self._port
        if port is None:
            raise DeviceError(f"{self.spec.text}: not connected")
        try:
            port.write(data)
        except _PORT_ERRORS as exc:
            raise DeviceError(f"{self.spec.text}: write failed: {exc}") from None


def open_device(spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic) -> SerialDevice:
    """A serial device for ``spec``, not yet opened (a bad parameter or calibration file raises DeviceError)."""
    return SerialDevice(spec, events, clock)


def enumerate_devices() -> list[DeviceInfo]:
    """The serial ports the system lists now, each with a spec that opens it at 115200 baud."""
    found = []
    for port in sorted(list_ports.comports(), key=lambda p: p.device):
        description = port.description if port.description and port.description != "n/a" else port.device
        if port.hwid and port.hwid != "n/a":
            description += f" ({port.hwid})"
        spec = f"serial://{quote(port.device, safe='/:')}?baud={DEFAULT_BAUD}"
        found.append(DeviceInfo("serial", spec, description))
    return found


def calibrate(
    spec: str | DeviceSpec,
    seconds: float,
    progress: Callable[[float, Calibrator], bool | None] | None = None,
    *,
    calibrator: Calibrator | None = None,
    margin: float = 0.02,
    interval: float = 0.1,
) -> Calibration:
    """Watch a serial device's raw values for ``seconds`` and return the ranges seen as a Calibration.

    What ``facepuppet calibrate`` runs while the user moves every sensor through its whole range. ``progress``
    is called about every ``interval`` seconds with the time elapsed and the :class:`Calibrator` (its ``ranges``
    so far, for a live display); returning True stops early. Pass your own ``calibrator`` to see afterwards
    which controls did not move (``calibrator.unmoved()``: they are left out of the result). The invert flags of
    the spec's existing ``calibration`` file, when it can be read, are kept. No readings at all is a DeviceError.
    """
    if isinstance(spec, str):
        spec = parse_spec(spec)
    if spec.scheme != "serial":
        raise DeviceError(f"{spec.text}: only serial devices are calibrated this way")
    calibrator = calibrator if calibrator is not None else Calibrator()
    events = EventQueue()
    device = SerialDevice(spec, events, raw=True)
    base = None
    if device.calibration_path is not None:
        try:
            base = Calibration.load(device.calibration_path)
        except CalibrationError:
            base = None  # it is being replaced
    device.open(wait=True)
    try:
        start = time.monotonic()
        next_report = start
        while True:
            now = time.monotonic()
            elapsed = now - start
            if now >= next_report:
                next_report = now + interval
                if progress is not None and progress(min(elapsed, seconds), calibrator):
                    break
            if elapsed >= seconds:
                break
            first = events.get(timeout=max(0.0, min(next_report, start + seconds) - now))
            for event in [first, *events.drain()] if first is not None else ():
                if event.control != STATUS:
                    calibrator.add(event.control, event.value)
    finally:
        device.close()
    for event in events.drain():
        if event.control != STATUS:
            calibrator.add(event.control, event.value)
    if not calibrator.samples:
        raise DeviceError(
            f"{spec.text}: no readings in {seconds:g} s ({device.parser.stats.summary()}); "
            f"is the sketch printing lines at {device.baud} baud?"
        )
    return calibrator.calibration(margin=margin, base=base, device=spec.text)
