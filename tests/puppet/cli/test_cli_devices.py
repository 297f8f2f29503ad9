"""What ``facepuppet devices``, ``learn`` and the live commands say: every kind looked for, why a kind cannot
work here, the learned entry as written, which mapping drives each device, a missing device as not connected."""

from __future__ import annotations

import argparse
import types

import pytest

import devices
from puppet.cli import common
from puppet.cli.main import main
from puppet.errors import UsageError


def _fake_backends(monkeypatch):
    real = devices.backend

    def fake(scheme):
        if scheme == "midi":
            raise devices.DeviceError("MIDI through ALSA is unavailable here: no sequencer [alsa]")
        if scheme == "gamepad":

            def broken():
                raise RuntimeError("joystick system not available")

            return types.SimpleNamespace(enumerate_devices=broken)
        if scheme == "hid":
            return types.SimpleNamespace(
                enumerate_devices=list, availability_notes=lambda: ["no permission to read 1 of 1 hidraw node(s)"]
            )
        if scheme == "serial":
            return types.SimpleNamespace(enumerate_devices=list)
        return real(scheme)

    monkeypatch.setattr(devices, "backend", fake)
    monkeypatch.setenv("COLUMNS", "400")


def test_devices_reports_every_kind_with_none_found_and_why(monkeypatch, capsys):
    _fake_backends(monkeypatch)
    assert main(["devices"]) == 0
    out = capsys.readouterr().out
    for label in devices.KIND_LABELS.values():
        assert label in out, label
    assert out.count("none found") == 3  # HID devices, serial ports, replayed logs
    assert out.count("unavailable here") >= 2  # MIDI and gamepads, in the table and in their notes
    assert "MIDI ports: MIDI through ALSA is unavailable here: no sequencer [alsa]" in out  # not eaten as markup
    assert "gamepads: gamepads are unavailable here: joystick system not available" in out
    assert "HID devices: no permission to read 1 of 1 hidraw node(s)" in out
    assert "keyboard://" in out and "osc://127.0.0.1:9000" in out and "vmc://" in out


def test_devices_kind_filter_and_an_unknown_kind(monkeypatch, capsys):
    _fake_backends(monkeypatch)
    assert main(["devices", "--kind", "serial"]) == 0
    out = capsys.readouterr().out
    assert "serial ports" in out and "none found" in out and "MIDI" not in out
    assert main(["devices", "--kind", "midj"]) == 2
    assert "unknown device kind 'midj'" in capsys.readouterr().err


def test_hid_notes_the_hidraw_nodes_this_user_may_not_read(tmp_path, monkeypatch):
    from devices import hid_device

    for n in ("hidraw0", "hidraw1"):
        (tmp_path / n).write_text("")
    monkeypatch.setattr("os.access", lambda path, mode: str(path).endswith("hidraw0"))
    (note,) = hid_device.availability_notes(str(tmp_path))
    assert "1 of 2 hidraw node(s) (hidraw1)" in note and "udev rule" in note
    monkeypatch.setattr("os.access", lambda path, mode: True)
    assert hid_device.availability_notes(str(tmp_path)) == []


def test_learn_echoes_the_entry_with_its_brackets(tmp_path, capsys):
    script = tmp_path / "ramp.toml"
    script.write_text(
        'version = 1\n[[control]]\nname = "knob7"\nwave = "ramp"\nstart = 0.2\nend = 0.9\nbegin = 0.1\nfinish = 0.4\n'
    )
    out = tmp_path / "learned.toml"
    argv = ["learn", "--device", f"sim://{script}", "--target", "pc2", "--mapping", str(out), "--seconds", "5"]
    assert main(argv) == 0
    said = capsys.readouterr().out
    assert "knob7 -> pc2" in said and "[[map]]" in said


@pytest.fixture(scope="module")
def model():
    from puppet.live.stage import open_stage

    return open_stage(None, None, None, None).model


def test_the_rig_says_which_mapping_drives_each_device(model, capsys):
    args = argparse.Namespace(device=["sim://sim_demo", "keyboard://"], mapping=None, rate=60.0)
    common.rig_from(args, model, say=True).close()
    lines = capsys.readouterr().out.splitlines()
    assert "sim://sim_demo -> sim_default.toml (shipped)" in lines
    assert "keyboard:// -> sim_default.toml (shipped)" in lines
    common.rig_from(args, model).close()  # record does not say it
    assert capsys.readouterr().out == ""


def test_a_missing_device_is_not_connected_before_any_mapping_is_asked_for(model, monkeypatch):
    def missing(spec, events, clock=None, wait=True):
        raise devices.DeviceError("no MIDI input port matches 'nosuchdevice'; available: 'nanoKONTROL2' (alsa)")

    monkeypatch.setattr(devices, "open_device", missing)
    args = argparse.Namespace(device=["midi://nosuchdevice"], mapping=None, rate=60.0)
    monkeypatch.setattr("puppet.live.rig.shipped_mapping", lambda spec: None)
    with pytest.raises(UsageError) as err:
        common.rig_from(args, model)
    text = str(err.value)
    assert text.startswith("midi://nosuchdevice is not connected: no MIDI input port matches")
    assert "'nanoKONTROL2'" in text and "mapping" not in text


def test_not_connected_lists_what_is(monkeypatch):
    found = [devices.DeviceInfo("serial", "serial:///dev/ttyUSB0?baud=115200", "an Arduino")]
    monkeypatch.setattr(devices, "list_devices", lambda kinds=None: (found, []))
    exc = devices.DeviceError("serial:///dev/nosuch: cannot open /dev/nosuch: no such port")
    assert common.not_connected("serial:///dev/nosuch", exc) == (
        "serial:///dev/nosuch is not connected: cannot open /dev/nosuch: no such port; "
        "connected: serial:///dev/ttyUSB0?baud=115200"
    )
    monkeypatch.setattr(devices, "list_devices", lambda kinds=None: ([], []))
    assert common.not_connected("serial:///dev/nosuch", exc).endswith("; connected: none")
    same = devices.DeviceError("gamepad://0: no gamepad is connected")
    assert common.not_connected("gamepad://0", same) == "gamepad://0: no gamepad is connected"
