"""A live rig: the devices a performer plays, their mapping and the frame engine, opened and closed together.

The devices' threads fill one event queue; :meth:`LiveRig.poll` drains it and steps the engine, so whoever
owns the frame (the studio window, the headless recorder) gets the coefficients and the device status from one
object. Device imports stay here and in ``devices``, out of the engine.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from puppet.face.model import FaceModel
from puppet.live.engine import Engine
from puppet.live.mapping import Mapping, load_mapping
from puppet.resources import mappings_dir, resolve


@dataclass(frozen=True)
class DeviceStatus:
    """What the status panel shows for one device."""

    name: str
    spec: str
    status: str
    error: str | None
    last: str


def shipped_mapping(spec_text: str, profile: str | None = None) -> Path | None:
    """The mapping shipped in ``mappings/`` for a device (by its profile name, else its kind), if any."""
    from devices import parse_spec

    spec = parse_spec(spec_text)
    scheme = spec.scheme
    profile = profile or spec.param("profile")
    if profile is None and scheme == "midi":
        from devices.midi_profiles import find_profile

        found = find_profile(spec.target)
        profile = getattr(found, "id", None) if found is not None else None
    if profile is None and scheme == "hid" and ":" in spec.target:
        from devices.hid_report import profile_for

        try:
            vid, pid = (int(x, 16) for x in spec.target.split(":")[:2])
            found = profile_for(vid, pid)
        except ValueError:
            found = None
        profile = found.name if found is not None else None
    names = []
    if profile:
        names.append(f"{profile.lower()}_default.toml")
    names.append(f"{scheme}_default.toml")
    for n in names:
        p = mappings_dir() / n
        if p.is_file():
            return p
    return None


class LiveRig:
    """Open ``specs`` on one queue, evaluate ``mapping`` on ``model`` at ``rate`` Hz."""

    def __init__(
        self,
        model: FaceModel,
        specs: list[str],
        mapping: Mapping | str | Path,
        rate: float = 60.0,
        clock=time.monotonic,
        wait: bool = False,
    ) -> None:
        import devices

        if not isinstance(mapping, Mapping):
            mapping = load_mapping(resolve("mapping", mapping), k=model.k)
        self.mapping = mapping
        self.events = devices.EventQueue()
        self.clock = clock
        self.engine = Engine(model, mapping, rate=rate)
        self.devices = []
        self.specs = list(specs)
        self.log: list = []
        self.keep_log = False
        self.last_events: list = []
        self.last_steps: list = []
        self._said: dict[int, str] = {}
        try:
            for spec in specs:
                self.devices.append(devices.open_device(spec, self.events, clock, wait=wait))
        except Exception:
            self.close()
            raise

    @property
    def driven(self) -> np.ndarray:
        """(k,) bool: the components the mapping drives."""
        return self.engine.driven

    @property
    def active(self) -> np.ndarray:
        """(k,) bool: the driven components whose controls have sent a value (the rest follow playback)."""
        return self.engine.driven & self.engine.state.active

    def poll(self, now: float | None = None, recording: bool = False) -> np.ndarray:
        """Drain the queue and advance the engine to the clock (as many steps as have come due); returns the
        (k,) coefficients of the latest step (never an interpolation, which would show the face a step late).
        While ``recording``, a stall skips no step (each is made, late), so the take has no gap."""
        events = self.events.drain()
        self.last_events = events
        if self.keep_log:
            self.log.extend(events)
        now = self.clock() if now is None else now
        if recording:
            self.last_steps = self.engine.advance(events, now, catch_up=None)
        else:
            self.last_steps = self.engine.advance(events, now)
        return self.engine.coefficients

    def keyboard(self):
        """The keyboard fader box among the devices, if one is open (the window feeds it keys)."""
        return next((d for d in self.devices if d.scheme == "keyboard"), None)

    def status(self) -> list[DeviceStatus]:
        """Each device's state and the last control it sent."""
        out = []
        for d, spec in zip(self.devices, self.specs, strict=False):
            last = ""
            for (dev, ctl), v in reversed(list(self.engine.last_values.items())):
                if dev == d.name:
                    last = f"{ctl} {v:.3f}"
                    break
            out.append(DeviceStatus(d.name, spec, d.status, d.error, last))
        return out

    def device_news(self) -> list[str]:
        """One line per device whose connection changed since the last call (the first call: those not open),
        saying why it went (``midi:x disconnected: MIDI port 'x' went away; waiting for it to come back``) or
        that it is back: what a recorder without a window tells the performer."""
        lines = []
        for d in self.devices:
            status, before = d.status, self._said.get(id(d), "open")
            if status == before or status in ("connecting", "closed"):
                continue
            self._said[id(d)] = status
            if status == "open":
                lines.append(f"{d.spec.text} connected again")
            else:
                why = f": {d.error}" if d.error else ""
                lines.append(f"{d.spec.text} disconnected{why}; waiting for it to come back")
        return lines

    def close(self) -> None:
        for d in self.devices:
            d.close()
        self.devices = []


def default_devices() -> tuple[list[str], Path | None, str]:
    """What ``facepuppet perform`` plays with no flags: the first connected device with a shipped mapping,
    else the keyboard. Returns (specs, mapping path, a sentence saying what was chosen)."""
    from devices import list_devices

    # only the kinds a default can be: a serial port, OSC or a virtual port is named with --device
    found, _ = list_devices(["midi", "gamepad", "hid"])
    for info in found:
        if info.scheme in ("keyboard", "sim", "replay", "osc"):
            continue
        if info.scheme == "serial" or "virtual:" in info.spec:
            continue  # a serial port or a virtual port could be anything: name it with --device
        m = shipped_mapping(info.spec, getattr(info, "profile", None))
        if m is not None:
            return [info.spec], m, f"found {info.description}: {info.spec} with {m.name}"
    m = mappings_dir() / "keyboard_default.toml"
    return ["keyboard://"], m, "no known controller found: the keyboard is the fader box (hold 1-8, Shift lowers)"
