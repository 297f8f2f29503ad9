"""Gamepads through pygame (SDL2): the game-controller layout where SDL knows the pad, else the raw joystick.

Specs: ``gamepad://0`` (the first pad connected, in SDL's order), ``gamepad://Xbox`` (a name substring, see
:func:`~devices.base.match_name`), ``gamepad://`` (the first pad); ``?layout=joystick`` forces the raw joystick
controls on a pad SDL has a mapping for, ``?layout=controller`` refuses a pad it has none for; ``?name=`` names
the device in its events (default ``gamepad:TARGET``, e.g. ``gamepad:0``, so a mapping's ``device = "gamepad"``
matches it). Deadzones and curves are the mapping layer's business, not the driver's.

**Controls.** In the controller layout (SDL's game-controller database, ``pygame._sdl2.controller``): the axes
``leftx lefty rightx righty`` (-1..1, y positive *down*, as SDL reports them) and ``lefttrigger righttrigger``
(0..1), and the buttons ``a b x y back guide start leftstick rightstick leftshoulder rightshoulder dpup dpdown
dpleft dpright misc1 paddle1..paddle4 touchpad`` (0/1). Raw inputs that the pad's mapping does not bind are
reported as well, under their raw names, so nothing on the pad is lost. In the raw joystick layout: ``axis0..``
(-1..1), ``button0..`` (0/1) and ``hat0x hat0y ..`` (-1, 0 or 1; y positive down, like the sticks and like HID hat
switches, which is the opposite of pygame's own hat tuples). On connecting, a device reports the current value of
every axis and hat and every button that is held. A pad that is unplugged gives a status event (0.0); a pad with
the same SDL GUID and name plugged in again is bound to the same device, at whatever index and instance id it
comes back with, and its controls keep their names.

**Threading.** SDL wants its event queue pumped on the thread that initialised video, and pygame only pumps with
video initialised; every gamepad in the process shares that one queue. So one :class:`GamepadHub` per process
owns all pads, and it runs in one of two modes:

- *standalone* (no pygame window in the process): the hub starts one daemon thread, ``facepuppet-gamepad-sdl``,
  which initialises pygame's video (with ``SDL_VIDEODRIVER=dummy``, so no display is touched), joystick and
  controller subsystems, waits on pygame's queue (``pygame.event.wait`` with a short timeout; it releases the
  GIL), and shuts them all down again when the last gamepad device closes. One pumping thread, not one per
  device, because two threads draining one queue would steal each other's events.
- *window* (the studio window owns pygame's video on its own thread): the hub starts no thread and never pumps;
  the window's loop hands it every event it gets. The window calls ``GamepadHub.get().use_window()`` once on
  its thread, **before** ``pygame.display.init()``: devices opened before the window (``facepuppet perform``
  opens them first) run a standalone hub whose dummy video driver would otherwise still be initialised, and
  the window would come up on it, invisible. ``use_window`` stops that thread and shuts its video down (the
  devices see a disconnect and are back within :attr:`GamepadDevice.reconnect_interval`, bound to the same
  pads). Then the window passes ``hub.feed(event)`` every event of its loop (``feed`` ignores, cheaply, what
  is not a joystick or controller event) and calls ``hub.release_window()`` after closing its display, so that
  devices still open carry on standalone. If a device is opened while other code has pygame's display
  initialised, the hub assumes window mode and waits to be fed.

Either way each device's own reader thread (the base class's) only waits on a queue that the hub fills; no
device thread ever calls into pygame. ``SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS`` is set (unless already set) when
this module is imported, so that pads keep playing while the studio window is not focused; import this module
before pygame initialises its joystick subsystem for that to take effect.
"""

from __future__ import annotations

import itertools
import os
import queue
import re
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from devices.base import Device, DeviceDisconnected, DeviceError, DeviceInfo, DeviceSpec, match_name
from devices.events import Clock, ControlEvent, EventQueue

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")

import pygame  # noqa: E402 - the environment above must be set first

try:
    from pygame._sdl2 import controller as _controller
except ImportError:  # an SDL build or pygame without the game-controller API: raw joysticks only
    _controller = None

AXIS_NAMES = ("leftx", "lefty", "rightx", "righty", "lefttrigger", "righttrigger")
"""Controller axes in SDL's order (``SDL_CONTROLLER_AXIS_*``)."""
TRIGGERS = frozenset({"lefttrigger", "righttrigger"})
BUTTON_NAMES = (
    "a", "b", "x", "y", "back", "guide", "start", "leftstick", "rightstick", "leftshoulder", "rightshoulder",
    "dpup", "dpdown", "dpleft", "dpright", "misc1", "paddle1", "paddle2", "paddle3", "paddle4", "touchpad",
)  # fmt: skip
"""Controller buttons in SDL's order (``SDL_CONTROLLER_BUTTON_*``)."""
LAYOUTS = ("auto", "controller", "joystick")
POLL_MS = 20
"""How long the standalone thread waits on pygame's queue at a time: the longest its shutdown takes to notice."""

_RAW_EVENTS = (pygame.JOYAXISMOTION, pygame.JOYHATMOTION, pygame.JOYBUTTONDOWN, pygame.JOYBUTTONUP)
_CONTROLLER_EVENTS = (pygame.CONTROLLERAXISMOTION, pygame.CONTROLLERBUTTONDOWN, pygame.CONTROLLERBUTTONUP)
EVENT_TYPES = frozenset(
    (
        *_RAW_EVENTS,
        *_CONTROLLER_EVENTS,
        pygame.JOYDEVICEADDED,
        pygame.JOYDEVICEREMOVED,
        pygame.CONTROLLERDEVICEREMAPPED,
    )
)
"""The pygame event types :meth:`GamepadHub.feed` acts on."""

_BINDING = re.compile(r"^[+-]?([abh])(\d+)(?:\.\d+)?~?$")


def _axis(value: float) -> float:
    return min(1.0, max(-1.0, float(value)))


def _controller_axis(name: str, raw: int) -> float:
    """A controller axis from SDL's -32768..32767 (triggers: 0..32767) to -1..1 (triggers 0..1)."""
    v = raw / 32767.0
    return min(1.0, max(0.0, v)) if name in TRIGGERS else min(1.0, max(-1.0, v))


def _mapping(controller: Any) -> dict[str, str]:
    """A controller's SDL mapping as {output: input}, e.g. {"a": "b0", "leftx": "a0"}."""
    try:
        mapping = controller.get_mapping()
    except (pygame.error, AttributeError):
        return {}
    if isinstance(mapping, str):  # an SDL mapping string: GUID,name,a:b0,b:b1,...
        pairs = (item.split(":", 1) for item in mapping.split(",")[2:] if ":" in item)
        mapping = {k: v for k, v in pairs}
    return {str(k): str(v) for k, v in mapping.items()}


def _raw_bound(mapping: dict[str, str]) -> frozenset[str]:
    """The raw control names a mapping binds (``axis2``, ``button0``, ``hat0x``/``hat0y``)."""
    out: set[str] = set()
    for value in mapping.values():
        m = _BINDING.match(value.strip())
        if m is None:
            continue
        kind, n = m.group(1), m.group(2)
        if kind == "a":
            out.add(f"axis{n}")
        elif kind == "b":
            out.add(f"button{n}")
        else:
            out.update((f"hat{n}x", f"hat{n}y"))
    return frozenset(out)


@dataclass(frozen=True)
class PadInfo:
    """A connected pad as the hub sees it: its index now, name, SDL GUID, and which device holds it."""

    index: int
    name: str
    guid: str
    instance_id: int
    controller: bool
    owner: str | None = None


@dataclass(eq=False)
class _Pad:
    instance_id: int
    seq: int
    name: str
    guid: str
    joystick: Any
    controller: Any
    raw_bound: frozenset[str]
    mapped: frozenset[str]
    last: dict[str, tuple[float, str, str]] = field(default_factory=dict)  # control -> (value, kind, source)
    owner: GamepadDevice | None = None


class _Detached:
    def __init__(self, reason: str) -> None:
        self.reason = reason


_WAKE = object()


class GamepadHub:
    """The one owner of pygame's joysticks in a process: opens every pad, turns its events into controls and
    hands them to the device bound to that pad. See the module docstring for its two modes."""

    _instance: GamepadHub | None = None
    _instance_lock = threading.Lock()

    def __init__(self) -> None:
        self._lock = threading.RLock()  # pads and bindings
        self._lifecycle = threading.Lock()  # mode changes: start/stop of the standalone thread, window hand-over
        self._pads: dict[int, _Pad] = {}
        self._seq = itertools.count()
        self._devices: set[GamepadDevice] = set()
        self._mode: str | None = None  # None, "standalone" or "window"
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._start_error: BaseException | None = None
        self._window_ready = False
        self._window_inited: list[str] = []

    @classmethod
    def get(cls) -> GamepadHub:
        """The process's hub (created on first use)."""
        with cls._instance_lock:
            if cls._instance is None:
                cls._instance = cls()
            return cls._instance

    # ---- public ------------------------------------------------------------------------------------------
    @property
    def mode(self) -> str | None:
        """``"standalone"``, ``"window"``, or None while no gamepad device is open and no window feeds it."""
        return self._mode

    @property
    def active(self) -> bool:
        """Whether the hub is watching pads now (its thread runs, or a window has started feeding it)."""
        return self._mode == "standalone" or (self._mode == "window" and self._window_ready)

    def pads(self) -> list[PadInfo]:
        """The pads the hub has open, in SDL's order."""
        with self._lock:
            pads = sorted(self._pads.values(), key=lambda p: p.seq)
            return [
                PadInfo(
                    i, p.name, p.guid, p.instance_id, p.controller is not None, p.owner.name if p.owner else None
                )
                for i, p in enumerate(pads)
            ]

    def use_window(self) -> None:
        """Switch to window mode: call on the window's thread, before it initialises pygame's display.

        A running standalone thread is stopped first (its devices see a disconnect and reconnect through the
        window); the joystick subsystems are initialised on this thread and the pads present are opened.
        """
        with self._lifecycle:
            if self._mode == "standalone":
                self._stop_standalone()
            self._mode = "window"
            self._window_inited = self._init_sdl(video=False)
            with self._lock:
                self._scan()
            self._window_ready = True

    def feed(self, event: Any) -> bool:
        """Hand the hub one pygame event from the window's loop; True when it was a gamepad event."""
        if event.type not in EVENT_TYPES:
            return False
        if self._mode != "window" or not self._window_ready:
            self.use_window()
        with self._lock:
            self._handle(event)
        return True

    def release_window(self) -> None:
        """Leave window mode (call after the window closed its display): pads are let go, and devices still
        open carry on through a standalone thread."""
        with self._lifecycle:
            if self._mode != "window":
                return
            with self._lock:
                self._drop_pads("the window that fed the gamepads closed", close=True)
            self._quit(self._window_inited)
            self._window_inited = []
            self._window_ready = False
            self._mode = None

    # ---- for GamepadDevice -------------------------------------------------------------------------------
    def _register(self, dev: GamepadDevice) -> None:
        with self._lock:
            self._devices.add(dev)

    def _unregister(self, dev: GamepadDevice) -> None:
        with self._lifecycle:
            with self._lock:
                self._devices.discard(dev)
                for p in self._pads.values():
                    if p.owner is dev:
                        p.owner = None
                idle = not self._devices
            if idle and self._mode == "standalone":
                self._stop_standalone()

    def _ensure_running(self) -> None:
        with self._lifecycle:
            if self._mode == "standalone" and self._thread is not None and self._thread.is_alive():
                return
            if self._mode == "window":
                if pygame.display.get_init() or self._window_ready:
                    return
                self._mode = None  # the window that should have fed us has gone: carry on standalone
                with self._lock:
                    self._drop_pads("the window that fed the gamepads closed", close=False)
            if pygame.display.get_init():
                # Someone else (the studio window) owns pygame's video, and with it the event queue: its loop
                # must feed us. Pumping here, on another thread, would break SDL's rule.
                self._mode = "window"
                self._window_ready = False
                return
            self._start_standalone()

    def _bind(self, dev: GamepadDevice) -> None:
        with self._lock:
            pads = sorted(self._pads.values(), key=lambda p: p.seq)
            if dev.binding is not None:
                guid, name = dev.binding
                free = [p for p in pads if p.guid == guid and p.name == name and p.owner is None]
                if not free:
                    raise DeviceError(f"{dev.spec.text}: {name!r} is not connected (waiting for it to come back)")
                pad = free[0]
            else:
                pad = self._resolve(dev, pads)
            pad.owner = dev
            dev.binding = (pad.guid, pad.name)
            dev.pad = PadInfo(pads.index(pad), pad.name, pad.guid, pad.instance_id, pad.controller is not None)
            for control, (value, kind, source) in pad.last.items():
                if self._visible(pad, dev, control, source) and (kind != "button" or value):
                    dev._deliver(control, value, kind)

    def _unbind(self, dev: GamepadDevice) -> None:
        with self._lock:
            for p in self._pads.values():
                if p.owner is dev:
                    p.owner = None

    # ---- internals ---------------------------------------------------------------------------------------
    def _resolve(self, dev: GamepadDevice, pads: list[_Pad]) -> _Pad:
        target = dev.spec.target.strip()
        if not pads:
            hint = ""
            if self._mode == "window" and not self._window_ready:
                hint = (
                    "; a pygame window is open in this process, so its event loop must hand events to "
                    "GamepadHub.get().feed(event)"
                )
            raise DeviceError(f"{dev.spec.text}: no gamepad is connected{hint}")
        listing = ", ".join(f"{i}: {p.name!r}" for i, p in enumerate(pads))
        if target == "" or target.isdigit():
            i = int(target or 0)
            if i >= len(pads):
                raise DeviceError(f"{dev.spec.text}: there is no gamepad {i}; connected: {listing}")
            name, matches = pads[i].name, [pads[i]]
        else:
            name = match_name(target, dict.fromkeys(p.name for p in pads), "gamepad")
            matches = [p for p in pads if p.name == name]
        if dev.layout == "controller":
            if not any(p.controller is not None for p in matches):
                raise DeviceError(
                    f"{dev.spec.text}: SDL has no game-controller mapping for {name!r} (GUID {matches[0].guid}); "
                    "use ?layout=joystick, or give SDL a mapping through SDL_GAMECONTROLLERCONFIG"
                )
            matches = [p for p in matches if p.controller is not None]
        free = [p for p in matches if p.owner is None]
        if not free:
            raise DeviceError(f"{dev.spec.text}: {name!r} is already open by another device; connected: {listing}")
        return free[0]

    @staticmethod
    def _visible(pad: _Pad, dev: GamepadDevice, control: str, source: str) -> bool:
        as_controller = pad.controller is not None and dev.layout != "joystick"
        if source == "controller":
            return as_controller
        return not (as_controller and control in pad.raw_bound)

    def _start_standalone(self) -> None:
        self._stop.clear()
        self._ready.clear()
        self._start_error = None
        thread = threading.Thread(target=self._run_standalone, name="facepuppet-gamepad-sdl", daemon=True)
        thread.start()
        if not self._ready.wait(10.0) or self._start_error is not None:
            self._stop.set()
            thread.join(2.0)
            raise DeviceError(f"gamepads are unavailable here: pygame could not start: {self._start_error}")
        self._thread = thread
        self._mode = "standalone"

    def _stop_standalone(self) -> None:
        thread, self._thread = self._thread, None
        self._stop.set()
        if thread is not None and thread is not threading.current_thread():
            thread.join(5.0)
        self._mode = None

    def _run_standalone(self) -> None:
        try:
            inited = self._init_sdl(video=True)
        except Exception as exc:  # noqa: BLE001 - reported to the device that asked for the hub
            self._start_error = exc
            self._ready.set()
            return
        try:
            with self._lock:
                self._scan()
            for ev in pygame.event.get():
                with self._lock:
                    self._handle(ev)
            self._ready.set()
            while not self._stop.is_set():
                ev = pygame.event.wait(POLL_MS)
                if ev.type == pygame.NOEVENT:
                    continue
                batch = [ev, *pygame.event.get()]
                with self._lock:
                    for e in batch:
                        self._handle(e)
        except Exception as exc:  # noqa: BLE001 - a dead hub must not take the process down; devices reconnect
            self._start_error = exc
            self._ready.set()
        finally:
            with self._lock:
                self._drop_pads("the gamepad hub stopped", close=True)
            self._quit(inited)

    @staticmethod
    def _init_sdl(video: bool) -> list[str]:
        """Initialise what is not yet initialised, on this thread; the list says what to quit later."""
        inited: list[str] = []
        try:
            if video and not pygame.display.get_init():
                prev = os.environ.get("SDL_VIDEODRIVER")
                os.environ["SDL_VIDEODRIVER"] = "dummy"
                try:
                    pygame.display.init()
                finally:
                    if prev is None:
                        os.environ.pop("SDL_VIDEODRIVER", None)
                    else:
                        os.environ["SDL_VIDEODRIVER"] = prev
                inited.append("display")
            if not pygame.joystick.get_init():
                pygame.joystick.init()
                inited.append("joystick")
            if _controller is not None and not _controller.get_init():
                _controller.init()
                inited.append("controller")
        except BaseException:
            GamepadHub._quit(inited)  # leave pygame as it was found
            raise
        return inited

    @staticmethod
    def _quit(inited: list[str]) -> None:
        for what in reversed(inited):
            try:
                if what == "controller" and _controller is not None:
                    _controller.quit()
                elif what == "joystick":
                    pygame.joystick.quit()
                elif what == "display":
                    pygame.display.quit()
            except pygame.error:
                pass

    def _scan(self) -> None:
        for index in range(pygame.joystick.get_count()):
            self._add(index)

    def _add(self, index: int) -> None:
        try:
            joy = pygame.joystick.Joystick(index)
            if not joy.get_init():
                joy.init()
            iid = joy.get_instance_id()
            name, guid = joy.get_name(), joy.get_guid()
        except pygame.error:
            return
        if iid in self._pads:
            return
        ctl = None
        if _controller is not None:
            try:
                if _controller.is_controller(index) and _controller.name_forindex(index) is not None:
                    ctl = _controller.Controller(index)
            except pygame.error:
                ctl = None
        mapping = _mapping(ctl) if ctl is not None else {}
        mapped = frozenset(k.lstrip("+-") for k in mapping) & frozenset(AXIS_NAMES + BUTTON_NAMES)
        pad = _Pad(iid, next(self._seq), name, guid, joy, ctl, _raw_bound(mapping), mapped)
        self._snapshot(pad)
        self._pads[iid] = pad

    @staticmethod
    def _snapshot(pad: _Pad) -> None:
        """The pad's current values, read on the SDL thread when it is opened."""
        j, last = pad.joystick, pad.last
        try:
            for i in range(j.get_numaxes()):
                last[f"axis{i}"] = (_axis(j.get_axis(i)), "continuous", "raw")
            for i in range(j.get_numbuttons()):
                last[f"button{i}"] = (float(bool(j.get_button(i))), "button", "raw")
            for i in range(j.get_numhats()):
                x, y = j.get_hat(i)
                last[f"hat{i}x"] = (float(x), "continuous", "raw")
                last[f"hat{i}y"] = (float(-y), "continuous", "raw")
            c = pad.controller
            if c is not None:
                for a, name in enumerate(AXIS_NAMES):
                    if name in pad.mapped:
                        last[name] = (_controller_axis(name, c.get_axis(a)), "continuous", "controller")
                for b, name in enumerate(BUTTON_NAMES):
                    if name in pad.mapped:
                        last[name] = (float(bool(c.get_button(b))), "button", "controller")
        except pygame.error:
            pass

    def _remove(self, instance_id: int) -> None:
        pad = self._pads.pop(instance_id, None)
        if pad is not None:
            self._let_go(pad, f"{pad.name!r} was unplugged", close=True)

    def _drop_pads(self, reason: str, close: bool) -> None:
        pads, self._pads = list(self._pads.values()), {}
        for pad in pads:
            self._let_go(pad, reason, close)

    @staticmethod
    def _let_go(pad: _Pad, reason: str, close: bool) -> None:
        owner, pad.owner = pad.owner, None
        if owner is not None:
            owner._inbox.put(_Detached(reason))
        if close:
            for obj in (pad.controller, pad.joystick):
                try:
                    if obj is not None:
                        obj.quit()
                except pygame.error:
                    pass

    def _handle(self, ev: Any) -> None:
        """Apply one pygame event (on the thread that pumps; the caller holds the lock)."""
        t = ev.type
        if t == pygame.JOYDEVICEADDED:
            self._add(ev.device_index)
            return
        if t == pygame.JOYDEVICEREMOVED:
            self._remove(ev.instance_id)
            return
        pad = self._pads.get(getattr(ev, "instance_id", None))
        if pad is None:
            return
        if t == pygame.JOYAXISMOTION:
            self._emit(pad, f"axis{ev.axis}", _axis(ev.value), "continuous", "raw")
        elif t == pygame.JOYBUTTONDOWN or t == pygame.JOYBUTTONUP:
            self._emit(pad, f"button{ev.button}", 1.0 if t == pygame.JOYBUTTONDOWN else 0.0, "button", "raw")
        elif t == pygame.JOYHATMOTION:
            x, y = ev.value
            self._emit(pad, f"hat{ev.hat}x", float(x), "continuous", "raw")
            self._emit(pad, f"hat{ev.hat}y", float(-y), "continuous", "raw")
        elif t == pygame.CONTROLLERAXISMOTION:
            if 0 <= ev.axis < len(AXIS_NAMES):
                name = AXIS_NAMES[ev.axis]
                self._emit(pad, name, _controller_axis(name, ev.value), "continuous", "controller")
        elif t == pygame.CONTROLLERBUTTONDOWN or t == pygame.CONTROLLERBUTTONUP:
            name = BUTTON_NAMES[ev.button] if 0 <= ev.button < len(BUTTON_NAMES) else f"cbutton{ev.button}"
            self._emit(pad, name, 1.0 if t == pygame.CONTROLLERBUTTONDOWN else 0.0, "button", "controller")
        elif t == pygame.CONTROLLERDEVICEREMAPPED and pad.controller is not None:
            mapping = _mapping(pad.controller)
            pad.raw_bound = _raw_bound(mapping)
            pad.mapped = frozenset(k.lstrip("+-") for k in mapping) & frozenset(AXIS_NAMES + BUTTON_NAMES)

    def _emit(self, pad: _Pad, control: str, value: float, kind: str, source: str) -> None:
        prev = pad.last.get(control)
        if prev is not None and prev[0] == value:
            return  # SDL repeats values (e.g. when a pad is opened): only changes are events
        pad.last[control] = (value, kind, source)
        dev = pad.owner
        if dev is not None and self._visible(pad, dev, control, source):
            dev._deliver(control, value, kind)


class GamepadDevice(Device):
    """One gamepad: bound to a pad by index or name on first connect, then to that pad's GUID and name."""

    scheme = "gamepad"
    reconnect_interval = 0.25

    def __init__(
        self, spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic, hub: GamepadHub | None = None
    ) -> None:
        target = spec.target.strip()
        super().__init__(
            spec, events, clock, name=spec.param("name") or (f"gamepad:{target}" if target else "gamepad")
        )
        self.hub = hub if hub is not None else GamepadHub.get()
        self.layout = spec.param("layout", "auto") or "auto"
        if self.layout not in LAYOUTS:
            raise DeviceError(
                f"{spec.text}: layout={self.layout!r} is not a layout; use one of {', '.join(LAYOUTS)}"
            )
        self.binding: tuple[str, str] | None = None
        """The (SDL GUID, name) of the pad this device follows, once it has found it."""
        self.pad: PadInfo | None = None
        """The pad as it was when this device last bound to it."""
        self._inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._pending_detach: str | None = None

    def close(self, timeout: float = 2.0) -> None:
        """Stop the reader thread and let go of the pad (and of pygame, when this was the last gamepad)."""
        super().close(timeout)
        self.hub._unregister(self)

    def _deliver(self, control: str, value: float, kind: str) -> None:
        self._inbox.put(ControlEvent(self.name, control, value, self.clock(), kind))

    # ---- Device ------------------------------------------------------------------------------------------
    def _connect(self) -> None:
        self._pending_detach = None
        while True:  # forget what a previous connection left behind
            try:
                self._inbox.get_nowait()
            except queue.Empty:
                break
        self.hub._register(self)
        try:
            self.hub._ensure_running()
            self.hub._bind(self)
        except DeviceError:
            if self._thread is None:  # open(wait=True) failing: no reader thread, nobody will close us
                self.hub._unregister(self)
            raise

    def _read(self) -> Iterable[ControlEvent]:
        if self._pending_detach is not None:
            reason, self._pending_detach = self._pending_detach, None
            raise DeviceDisconnected(reason)
        try:
            item = self._inbox.get(timeout=0.25)
        except queue.Empty:
            return ()
        out: list[ControlEvent] = []
        while True:
            if isinstance(item, _Detached):
                if not out:
                    raise DeviceDisconnected(item.reason)
                self._pending_detach = item.reason  # hand over the releases first, then disconnect
                break
            if item is not _WAKE:
                out.append(item)
            try:
                item = self._inbox.get_nowait()
            except queue.Empty:
                break
        return out

    def _disconnect(self) -> None:
        self.hub._unbind(self)

    def _interrupt(self) -> None:
        self._inbox.put(_WAKE)


def open_device(
    spec: DeviceSpec, events: EventQueue, clock: Clock = time.monotonic, hub: GamepadHub | None = None
) -> GamepadDevice:
    """A gamepad device for ``spec`` (not yet opened)."""
    return GamepadDevice(spec, events, clock, hub=hub)


def enumerate_devices() -> list[DeviceInfo]:
    """The pads connected now, each with its index, name and SDL GUID."""
    hub = GamepadHub.get()
    pads = hub.pads() if hub.active else _list_now(hub)
    return [
        DeviceInfo(
            "gamepad",
            f"gamepad://{p.index}",
            f"{p.name} (index {p.index}, GUID {p.guid}, {'controller' if p.controller else 'joystick'} layout)",
        )
        for p in pads
    ]


def _list_now(hub: GamepadHub) -> list[PadInfo]:
    """The pads SDL lists, read on this thread while the hub is idle (what this initialises, it quits)."""
    with hub._lifecycle:
        inited = GamepadHub._init_sdl(video=False)
        try:
            out = []
            for i in range(pygame.joystick.get_count()):
                j = pygame.joystick.Joystick(i)
                is_ctl = bool(_controller is not None and _controller.is_controller(i))
                out.append(PadInfo(i, j.get_name(), j.get_guid(), j.get_instance_id(), is_ctl))
            return out
        finally:
            GamepadHub._quit(inited)
