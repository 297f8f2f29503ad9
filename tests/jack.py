"""A private JACK server (dummy driver, 64 frames at 48 kHz) for the MIDI tests; skips where JACK cannot run."""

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
