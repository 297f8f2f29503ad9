"""A private JACK server (dummy driver, 64 frames at 48 kHz) for the MIDI tests, skipping where JACK cannot run,
and the tests' own JACK clients (a sender, a receiver), each in a MIDI process of its own
(:mod:`devices.midi_host`) so that rtmidi's JACK threads cannot take the test process down."""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager

import pytest


@contextmanager
def private_jack(prefix: str) -> Iterator[str]:
    """Start ``jackd`` under a name of its own and point JACK_DEFAULT_SERVER at it, so that every JACK client of
    the test process uses it; yields the name, and stops the server and restores the variable after."""
    midi = pytest.importorskip("devices.midi")
    if shutil.which("jackd") is None or shutil.which("jack_wait") is None:
        pytest.skip("jackd is not installed (apt-get install jackd2)")
    if "jack" not in midi.compiled_apis():
        pytest.skip("python-rtmidi was built without JACK")
    name = f"{prefix}-{os.getpid()}"
    old = os.environ.get("JACK_DEFAULT_SERVER")
    os.environ["JACK_DEFAULT_SERVER"] = name
    proc = subprocess.Popen(
        ["jackd", "-n", name, "-r", "-d", "dummy", "-r", "48000", "-p", "64"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        ready = subprocess.run(["jack_wait", "-w", "-t", "10"], capture_output=True, text=True, timeout=20)
        if ready.returncode != 0 or proc.poll() is not None:
            err = proc.stderr.read() if proc.poll() is not None else ready.stderr
            pytest.skip(f"jackd did not start: {(err or '').strip()[-300:]}")
        yield name
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        if old is None:
            os.environ.pop("JACK_DEFAULT_SERVER", None)
        else:
            os.environ["JACK_DEFAULT_SERVER"] = old


GAP = 0.0015
"""Seconds between paced sends (JACK drops bursts of more than about 80 messages within one period)."""


class Sender:
    """Another JACK client with a MIDI output port: a virtual one that the driver opens by name, or one connected
    to another client's input (``connect_to``)."""

    def __init__(self, client: str, port: str = "out", connect_to: str | None = None):
        from devices.midi_host import MidiHost

        self.client, self.port = client, port
        self.host: MidiHost | None = MidiHost()
        if connect_to is None:
            self.host.call("open_out", api="jack", client=client, virtual=port)
        else:
            names = self.host.call("ports", api="jack", kind="out")
            assert connect_to in names, names
            self.host.call("open_out", api="jack", client=client, port=connect_to, label=port)

    @property
    def name(self) -> str:
        return f"{self.client}:{self.port}"

    def send(self, *messages: list[int]) -> list[float]:
        """Send paced, :data:`GAP` apart; the monotonic time of each send."""
        return self.send_paced(list(messages))

    def send_paced(self, messages: list[list[int]], every: int = 1, gap: float = GAP) -> list[float]:
        """Send, sleeping ``gap`` seconds after each ``every`` messages; the monotonic time of each send."""
        timeout = 10.0 + 2 * gap * len(messages) / every
        return self.host.call("send", messages=messages, gap=gap, every=every, timeout=timeout)

    def abandon(self) -> None:
        """Drop a sender whose JACK server was killed: its process is killed, its client never closed."""
        if self.host is not None:
            self.host.kill()
            self.host = None

    def close(self) -> None:
        if self.host is not None:
            self.host.close()
            self.host = None


class Receiver:
    """A JACK MIDI input connected to another client's output port: every message it got."""

    def __init__(self, client: str, port: str):
        from devices.midi_host import MidiHost

        self.host = MidiHost()
        names = self.host.call("ports", api="jack", kind="in")
        assert port in names, names
        self.host.call("open_in", api="jack", client=client, port=port, label="in")
        self._got: list[list[int]] = []

    def messages(self, wait: float = 0.0) -> list[list[int]]:
        """Every message received so far (waiting up to ``wait`` seconds for a first new one)."""
        self._got += [m for _, m in self.host.messages(wait)]
        return self._got

    def close(self) -> None:
        self.host.close()
