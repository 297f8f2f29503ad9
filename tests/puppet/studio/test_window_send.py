"""The studio window sends each frame it draws (``perform --send``): the coefficients it shows and the capture's
head, to a python-osc receiver on loopback, in the real window under Xvfb; a sender's error shows once."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from puppet.capture.arkit import ARKIT_NAMES
from puppet.export.send import arkit_matrix, open_senders
from puppet.export.vmc import head_quaternion
from tests.osc_receiver import APPLY, OscReceiver


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_window_sends_the_frames_it_draws(xvfb):
    pytest.importorskip("pygame")
    from puppet.live.stage import open_stage
    from puppet.studio.window import StudioWindow

    ses = open_stage()
    model = ses.model
    closed = free_udp_port()
    with OscReceiver() as rx:
        senders = open_senders([f"vmc://127.0.0.1:{rx.port}", f"vmc://127.0.0.1:{closed}"], model)
        ticks = iter(np.arange(0, 10_000, 1 / 60))
        win = StudioWindow(
            model, None, ses.scores, ses.rate, size=(480, 270), levels=1, vsync=False,
            clock=lambda: float(next(ticks)), senders=senders, head=ses.head,
        )  # fmt: skip
        try:
            win.state.toggle_play()
            shown, frames_at = [], []
            for i in range(12):
                win.snapshot(dt=1 / 60)
                shown.append(win.coefficients().copy())
                frames_at.append(win.state.playback.frame)
                if i == 5:
                    win.state.set_slider(0, 2.0)  # a held slider is what is shown, and sent
            assert senders.flush(2.0)
            said = [win.message]
            win.snapshot(dt=1 / 60)
            shown.append(win.coefficients().copy())
            frames_at.append(win.state.playback.frame)
        finally:
            win.close()  # closes the senders too
        assert rx.wait(lambda: rx.count(APPLY) >= 13, 2.0)
        frames = rx.vmc_frames()
    assert len(frames) == 13
    want = model.rig_weights(np.array(shown, dtype=np.float64)) @ arkit_matrix(model)
    got = np.array([[f[n] for n in ARKIT_NAMES] for f in frames])
    np.testing.assert_allclose(got, want, atol=1e-5)
    jaw = ARKIT_NAMES.index("JawOpen")
    assert got[6:, jaw].mean() > got[:5, jaw].mean() + 0.1  # +2 sigma of component 1 opens the jaw
    want_q = np.array([head_quaternion(*ses.head[f]) for f in frames_at])
    np.testing.assert_allclose([f["_head"][3:] for f in frames], want_q, atol=1e-6)
    assert f"vmc://127.0.0.1:{closed}: nothing is listening" in said[0]
    assert "; start the receiver" not in said[0]  # the status line gets the first clause
