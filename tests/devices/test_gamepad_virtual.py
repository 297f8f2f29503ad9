"""Gamepad backend against SDL's virtual joystick: pads attached, moved, unplugged and plugged back through SDL
itself (the copy bundled with pygame, reached with ctypes), read through the real driver and pygame's events."""

from __future__ import annotations

import ctypes
import os
import sys
import threading
import time
from pathlib import Path

import pytest

pygame = pytest.importorskip("pygame")

from devices import gamepad  # noqa: E402
from devices.base import DeviceError, parse_spec  # noqa: E402
from devices.events import STATUS, ControlEvent, EventQueue  # noqa: E402

SDL_INIT_JOYSTICK = 0x200
TYPE_UNKNOWN, TYPE_GAMECONTROLLER = 0, 1
HAT_UP, HAT_RIGHT, HAT_DOWN, HAT_LEFT = 1, 2, 4, 8
PAD = "facepuppet test pad"
OTHER = "facepuppet other pad"
STICK = "facepuppet raw stick"


class VirtualJoystickDesc(ctypes.Structure):
    """SDL_VirtualJoystickDesc, version 1 (SDL 2.24 and later)."""

    _fields_ = [
        ("version", ctypes.c_uint16),
        ("type", ctypes.c_uint16),
        ("naxes", ctypes.c_uint16),
        ("nbuttons", ctypes.c_uint16),
        ("nhats", ctypes.c_uint16),
        ("vendor_id", ctypes.c_uint16),
        ("product_id", ctypes.c_uint16),
        ("padding", ctypes.c_uint16),
        ("button_mask", ctypes.c_uint32),
        ("axis_mask", ctypes.c_uint32),
        ("name", ctypes.c_char_p),
        ("userdata", ctypes.c_void_p),
        *[
            (n, ctypes.c_void_p)
            for n in ("Update", "SetPlayerIndex", "Rumble", "RumbleTriggers", "SetLED", "SendEffect")
        ],
    ]


def _find_sdl() -> ctypes.CDLL | None:
    """pygame's own SDL library (the wheel bundles it), so that ctypes talks to the SDL that pygame runs."""
    here = Path(pygame.__file__).parent
    candidates = [
        *sorted(here.parent.joinpath("pygame.libs").glob("libSDL2-2*.so*")),  # Linux wheels
        *sorted(here.joinpath(".dylibs").glob("libSDL2*.dylib")),  # macOS wheels
        here / "SDL2.dll",  # Windows wheels
    ]
    for path in candidates:
        if path.is_file():
            try:
                lib = ctypes.CDLL(str(path))
            except OSError:
                continue
            if hasattr(lib, "SDL_JoystickAttachVirtualEx"):
                return lib
    return None


@pytest.fixture(scope="module")
def sdl():
    lib = _find_sdl()
    if lib is None:
        pytest.skip("pygame's bundled SDL library (with virtual joysticks) was not found")
    lib.SDL_JoystickAttachVirtualEx.argtypes = [ctypes.POINTER(VirtualJoystickDesc)]
    lib.SDL_JoystickAttachVirtualEx.restype = ctypes.c_int
    lib.SDL_JoystickDetachVirtual.argtypes = [ctypes.c_int]
    lib.SDL_JoystickGetDeviceInstanceID.argtypes = [ctypes.c_int]
    lib.SDL_JoystickOpen.argtypes = [ctypes.c_int]
    lib.SDL_JoystickOpen.restype = ctypes.c_void_p
    lib.SDL_JoystickClose.argtypes = [ctypes.c_void_p]
    lib.SDL_JoystickSetVirtualAxis.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int16]
    lib.SDL_JoystickSetVirtualButton.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
    lib.SDL_JoystickSetVirtualHat.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
    lib.SDL_GetError.restype = ctypes.c_char_p
    lib.SDL_WasInit.argtypes = [ctypes.c_uint32]
    lib.SDL_WasInit.restype = ctypes.c_uint32
    return lib


class VirtualPad:
    """A pad made by SDL itself: attached, moved and detached as a real one would be."""

    def __init__(
        self, sdl, name: str, kind: int = TYPE_GAMECONTROLLER, axes: int = 6, buttons: int = 15, hats: int = 1
    ):
        self.sdl = sdl
        self._name = name.encode()  # kept alive while SDL may read it
        desc = VirtualJoystickDesc(version=1, type=kind, naxes=axes, nbuttons=buttons, nhats=hats, name=self._name)
        index = sdl.SDL_JoystickAttachVirtualEx(ctypes.byref(desc))
        if index < 0:
            raise RuntimeError(f"SDL_JoystickAttachVirtualEx: {sdl.SDL_GetError().decode()}")
        self.instance_id = sdl.SDL_JoystickGetDeviceInstanceID(index)
        self.handle = sdl.SDL_JoystickOpen(index)
        assert self.handle, sdl.SDL_GetError()
        self.attached = True

    def axis(self, i: int, value: int) -> None:
        assert self.sdl.SDL_JoystickSetVirtualAxis(self.handle, i, value) == 0

    def button(self, i: int, down: bool) -> None:
        assert self.sdl.SDL_JoystickSetVirtualButton(self.handle, i, int(down)) == 0

    def hat(self, i: int, value: int) -> None:
        assert self.sdl.SDL_JoystickSetVirtualHat(self.handle, i, value) == 0

    def detach(self) -> None:
        if not self.attached:
            return
        self.attached = False
        self.sdl.SDL_JoystickClose(self.handle)
        for index in range(self.sdl.SDL_NumJoysticks()):
            if self.sdl.SDL_JoystickGetDeviceInstanceID(index) == self.instance_id:
                self.sdl.SDL_JoystickDetachVirtual(index)
                return


class Rig:
    """Devices and virtual pads of one test; pads go first at the end, while SDL is still running."""

    def __init__(self, sdl) -> None:
        self.sdl = sdl
        self.events = EventQueue()
        self.devices: list[gamepad.GamepadDevice] = []
        self.pads: list[VirtualPad] = []
        self.log: list[ControlEvent] = []

    def device(self, spec: str, wait: bool = False) -> gamepad.GamepadDevice:
        dev = gamepad.open_device(parse_spec(spec), self.events)
        self.devices.append(dev)
        dev.open(wait=wait)
        deadline = time.monotonic() + 5.0
        while not gamepad.GamepadHub.get().active and time.monotonic() < deadline:
            time.sleep(0.005)  # without waiting, the reader thread starts the hub
        if self.sdl.SDL_WasInit(SDL_INIT_JOYSTICK) == 0:
            pytest.skip("the SDL library found is not the one pygame runs")
        return dev

    def pad(self, name: str, **kw) -> VirtualPad:
        pad = VirtualPad(self.sdl, name, **kw)
        self.pads.append(pad)
        return pad

    def wait_for(self, pred, timeout: float = 3.0) -> list[ControlEvent]:
        """The events up to and including the first that matches ``pred``."""
        seen: list[ControlEvent] = []
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            e = self.events.get(timeout=left)
            if e is None:
                break
            seen.append(e)
            self.log.append(e)
            if pred(e):
                return seen
        raise AssertionError(f"no matching event within {timeout} s; got {seen}")

    def value(self, control: str, value: float | None = None, device: str | None = None, approx: float = 1e-6):
        def pred(e: ControlEvent) -> bool:
            return (
                e.control == control
                and (value is None or abs(e.value - value) <= approx)
                and (device is None or e.device == device)
            )

        return self.wait_for(pred)[-1]

    def close(self) -> None:
        for pad in self.pads:
            pad.detach()
        for dev in self.devices:
            dev.close()


def status(value: float):
    return lambda e: e.control == STATUS and e.value == value


@pytest.fixture
def rig(sdl):
    hub = gamepad.GamepadHub.get()
    if pygame.display.get_init() and hub.mode is None:
        pytest.skip("pygame's display is open in this process: the hub would wait for a window to feed it")
    r = Rig(sdl)
    yield r
    r.close()
    assert hub.mode is None, hub.mode
    assert not pygame.display.get_init()  # the standalone hub shut down the video it started
    assert not any(t.name == "facepuppet-gamepad-sdl" for t in threading.enumerate())


def test_controller_layout_unplug_and_replug_keeps_the_binding(rig):
    dev = rig.device(f"gamepad://{PAD}")  # not there yet: it connects when the pad appears
    assert gamepad.GamepadHub.get().mode == "standalone"
    pad = rig.pad(PAD)
    seen = rig.wait_for(status(1.0))
    assert dev.status == "open" and dev.pad.name == PAD and dev.pad.controller
    guid = dev.pad.guid

    pad.axis(0, 16384)
    assert rig.value("leftx", 16384 / 32767).kind == "continuous"
    pad.axis(1, -32768)
    rig.value("lefty", -1.0)
    pad.axis(3, 32767)
    rig.value("righty", 1.0)
    pad.axis(5, 32767)  # triggers rest at -32768 on the raw axis, which the controller reports as 0
    rig.value("righttrigger", 1.0)
    pad.axis(4, 0)
    rig.value("lefttrigger", 0.5, approx=0.01)
    pad.button(0, True)
    e = rig.value("a", 1.0)
    assert e.kind == "button" and e.device == dev.name
    pad.button(3, True)
    rig.value("y", 1.0)
    pad.button(14, True)
    rig.value("dpright", 1.0)
    pad.button(3, False)
    rig.value("y", 0.0)
    pad.hat(0, HAT_UP | HAT_RIGHT)  # the mapping does not bind the hat: it comes through under its raw name
    rig.value("hat0y", -1.0)
    pad.hat(0, HAT_DOWN)
    seen = rig.wait_for(lambda e: e.control == "hat0y" and e.value == 1.0)
    assert ("hat0x", 0.0) in [(e.control, e.value) for e in seen]

    pad.detach()
    seen = rig.wait_for(status(0.0))
    released = {e.control: e.value for e in seen}
    assert released.get("a") == 0.0 and released.get("dpright") == 0.0  # SDL recentres before removing the pad
    assert dev.status == "disconnected"

    other = rig.pad(OTHER)  # a different pad is not taken for the one that went away
    time.sleep(2.5 * gamepad.GamepadDevice.reconnect_interval)
    assert dev.status == "disconnected"
    other.axis(0, 32767)

    again = rig.pad(PAD)  # the same pad back: a new instance id, another index
    assert again.instance_id != pad.instance_id
    rig.wait_for(status(1.0))
    assert dev.binding == (guid, PAD) and dev.pad.instance_id == again.instance_id
    again.axis(2, -32768)
    assert rig.value("rightx", -1.0).device == dev.name
    again.button(1, True)
    rig.value("b", 1.0)
    again.hat(0, HAT_LEFT)
    rig.value("hat0x", -1.0)

    names = {e.control for e in rig.log}
    assert not any(n.startswith(("axis", "button")) for n in names), names  # bound raw inputs stay hidden


def test_raw_joystick_layout(rig):
    dev = rig.device("gamepad://raw stick")  # the hub (and SDL's joystick subsystem) starts with it
    pad = rig.pad(STICK, kind=TYPE_UNKNOWN, axes=3, buttons=4, hats=1)
    rig.wait_for(status(1.0))
    with pytest.raises(DeviceError, match="no game-controller mapping"):
        rig.device(f"gamepad://{STICK}?layout=controller", wait=True)
    assert not dev.pad.controller
    pad.axis(2, -32768)
    rig.value("axis2", -1.0)
    pad.axis(0, 16384)
    rig.value("axis0", 16384 / 32767)
    pad.button(3, True)
    assert rig.value("button3", 1.0).kind == "button"
    pad.hat(0, HAT_LEFT | HAT_UP)
    rig.value("hat0x", -1.0)
    pad.hat(0, HAT_DOWN)
    rig.value("hat0y", 1.0)
    pad.button(3, False)
    rig.value("button3", 0.0)


def test_joystick_layout_on_a_controller_and_listing(rig):
    dev = rig.device(f"gamepad://{PAD}?layout=joystick")
    pad = rig.pad(PAD)
    seen = rig.wait_for(lambda e: e.control == "axis5")  # on connecting: the current value of every axis
    assert {e.control: e.value for e in seen}["axis5"] == -1.0  # a resting trigger on the raw axis
    pad.axis(4, 32767)
    rig.value("axis4", 1.0)
    pad.button(0, True)
    rig.value("button0", 1.0)

    infos = [i for i in gamepad.enumerate_devices() if PAD in i.description]
    assert len(infos) == 1
    assert infos[0].spec == f"gamepad://{dev.pad.index}" and dev.pad.guid in infos[0].description
    listed = {p.name: p for p in gamepad.GamepadHub.get().pads()}
    assert listed[PAD].owner == dev.name and listed[PAD].controller

    with pytest.raises(DeviceError, match="already open"):
        rig.device(f"gamepad://{PAD}", wait=True)
    with pytest.raises(DeviceError, match="no gamepad matches 'no such pad'"):
        rig.device("gamepad://no such pad", wait=True)
    with pytest.raises(DeviceError, match="there is no gamepad 9"):
        rig.device("gamepad://9", wait=True)
    with pytest.raises(DeviceError, match="layout='sideways' is not a layout"):
        gamepad.open_device(parse_spec("gamepad://0?layout=sideways"), EventQueue())


def test_window_mode_forwards_the_windows_events(sdl, monkeypatch):
    """The window's thread owns pygame's video and pumps; it hands every event to the hub, which starts no thread."""
    hub = gamepad.GamepadHub.get()
    if pygame.display.get_init():
        pytest.skip("pygame's display is already open in this process")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    hub.use_window()  # before the window initialises the display
    pygame.display.init()
    rig = Rig(sdl)
    try:
        rig.device(f"gamepad://{PAD}")
        pad = rig.pad(PAD)

        def pump_until(pred, timeout=3.0):
            deadline = time.monotonic() + timeout
            seen = []
            while time.monotonic() < deadline:
                for ev in pygame.event.get():
                    hub.feed(ev)
                while (e := rig.events.get(timeout=0.005)) is not None:
                    seen.append(e)
                    if pred(e):
                        return seen
            raise AssertionError(f"no matching event; got {seen}")

        pump_until(status(1.0))
        assert hub.mode == "window"
        assert not any(t.name == "facepuppet-gamepad-sdl" for t in threading.enumerate())
        pad.axis(0, -32768)
        pump_until(lambda e: e.control == "leftx" and e.value == -1.0)
        pad.button(2, True)
        pump_until(lambda e: e.control == "x" and e.value == 1.0)
        assert hub.feed(pygame.event.Event(pygame.USEREVENT)) is False
        pad.detach()
        pump_until(status(0.0))
    finally:
        rig.close()
        pygame.display.quit()
        hub.release_window()
    assert hub.mode is None and not pygame.joystick.get_init()


@pytest.mark.skipif(sys.platform != "linux", reason="the dummy video driver check is for Linux")
def test_standalone_hub_restores_the_environment(rig):
    before = os.environ.get("SDL_VIDEODRIVER")
    rig.device(f"gamepad://{PAD}")
    rig.pad(PAD)
    rig.wait_for(status(1.0))
    assert os.environ.get("SDL_VIDEODRIVER") == before  # dummy only while the hub initialised its video
