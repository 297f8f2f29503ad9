"""`facepuppet record` from a real MIDI port on a private JACK server, as a performer meets it: the port unplugged
mid-take is a warning that says why, plugged back a line that says so, and the take holds the events from both
sides of the gap."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.jack import Sender, private_jack

ROOT = Path(__file__).resolve().parents[3]
MAPPING = """version = 1
name = "one MIDI fader"

[[map]]
control = "cc7"
target = "pc1"
"""


@pytest.fixture(scope="module")
def jack():
    pytest.importorskip("rtmidi")
    with private_jack("facepuppet-record") as name:
        yield name


def test_a_midi_port_unplugged_mid_take_is_said_and_its_return_too(jack, tmp_path):
    from devices.events import STATUS
    from puppet.takes.journal import load_take

    (tmp_path / "fader.toml").write_text(MAPPING)
    client = f"fp-rec-{os.getpid()}"
    s = Sender(client)
    take = tmp_path / "t.take"
    proc = subprocess.Popen(
        [sys.executable, "-m", "puppet.cli", "record", "--device", f"midi://{s.name}?api=jack&profile=none",
         "--mapping", str(tmp_path / "fader.toml"), "--rate", "60", "--seconds", "6", "-o", str(take)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "COLUMNS": "200"},
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 20
        while not take.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(0.5)
        s.send_paced([[0xB0, 7, v] for v in range(0, 40)], gap=0.01)
        s.close()  # unplugged
        time.sleep(1.0)
        s = Sender(client)  # plugged back: a port of the same name
        time.sleep(1.5)  # the recorder finds it (its retries are half a second apart)
        s.send_paced([[0xB0, 7, v] for v in range(60, 100)], gap=0.01)
        out, err = proc.communicate(timeout=30)
    finally:
        s.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    said = out + err
    assert f"midi://{s.name}?api=jack&profile=none disconnected: MIDI port {s.name!r} went away" in said, said
    assert "connected again" in said, said
    t = load_take(take)
    values = [round(e.value * 127) for e in t.events if e.control == "cc7"]
    assert values[:40] == list(range(40)), values[:45]
    assert 60 in values and values[-1] == 99, values[-45:]
    status = [e.value for e in t.events if e.control == STATUS]
    assert status[:3] == [1.0, 0.0, 1.0], status
