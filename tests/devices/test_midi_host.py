"""The MIDI process (devices.midi_host) without a MIDI server: its commands, its errors, and how it ends."""

from __future__ import annotations

import os
import signal
import time

import pytest

pytest.importorskip("rtmidi")
from devices.base import DeviceError  # noqa: E402
from devices.midi_host import HostError, HostGone, MidiHost  # noqa: E402


def _gone(pid: int, timeout: float = 5.0) -> bool:
    """Whether process ``pid`` is gone (reaped) within ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.02)
    return False


def test_a_refused_command_is_a_device_error_with_the_childs_reason():
    host = MidiHost()
    try:
        with pytest.raises(HostError, match="no command 'nosuch'"):
            host.call("nosuch")
        with pytest.raises(HostError, match="no MIDI API 'oss'"):
            host.call("ports", api="oss", kind="in")
        with pytest.raises(HostError, match="no output is open"):
            host.call("send", messages=[[0xB0, 7, 1]])
        assert issubclass(HostError, DeviceError)  # one exception root: the CLI says it in one line
        assert host.alive()  # a refusal is not a crash
    finally:
        host.close()
    assert _gone(host.pid)


@pytest.mark.parametrize("sig", [signal.SIGSEGV, signal.SIGKILL])
def test_a_child_that_dies_is_host_gone_naming_the_signal(sig):
    host = MidiHost()
    os.kill(host.pid, sig)
    with pytest.raises(HostGone, match=f"crashed \\({signal.Signals(sig).name}\\)"):
        host.messages(2.0)
    assert not host.alive()
    with pytest.raises(HostGone):  # and it stays gone
        host.call("ports", api="jack", kind="in")
    assert _gone(host.pid)


def test_a_child_ends_when_its_parent_closes_the_pipe():
    host = MidiHost()
    host._proc.stdin.close()  # what the parent's death does to the child's stdin
    assert host._proc.wait(5) == 0  # it exits by itself, cleanly
    host.kill()


def test_a_hung_child_is_given_up_after_the_timeout():
    host = MidiHost()
    os.kill(host.pid, signal.SIGSTOP)
    try:
        with pytest.raises(HostGone, match="stopped answering"):
            host.call("ports", api="jack", kind="in", timeout=0.5)
    finally:
        host.kill()
    assert _gone(host.pid)
