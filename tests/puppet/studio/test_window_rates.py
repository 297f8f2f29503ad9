"""One clock, owned by the engine: the real window records the same take from the same timed input whether it
draws at 30, 60 or 144 frames a second (the engine steps at its own rate; a take is its steps)."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[3]
SECONDS = 2.0


def _events():
    """Three faders moving smoothly, a value every 7 ms (not on any frame's grid), and a button press."""
    from devices.events import ControlEvent

    out = []
    for i, t in enumerate(np.arange(0.0, SECONDS + 0.2, 0.007)):
        for j, name in enumerate(("fader1", "fader2", "fader3")):
            out.append(ControlEvent("sim:test", name, 0.5 + 0.45 * np.sin(2.1 * t + j), float(t)))
        if i in (40, 120):
            out.append(ControlEvent("sim:test", "button1", 1.0 if i == 40 else 0.0, float(t), "button"))
    return out


@functools.lru_cache(maxsize=4)
def _record(fps: int):
    from puppet.live.rig import LiveRig
    from puppet.live.stage import open_stage
    from puppet.resources import synthetic_capture_path
    from puppet.studio.window import StudioWindow

    ses = open_stage(synthetic_capture_path())
    now = [0.0]
    clock = lambda: now[0]  # noqa: E731 - one injected clock for the window and the engine
    rig = LiveRig(ses.model, [], ROOT / "mappings" / "sim_default.toml", clock=clock)
    win = StudioWindow(
        ses.model, ses.new_face, ses.scores, ses.rate, size=(320, 180), vsync=False, rig=rig, clock=clock
    )
    try:
        win.state.playback.playing = False  # the undriven components hold still: only the engine moves
        win.recorder.count_in = 0
        win.recorder.toggle()
        pending = _events()
        for i in range(int(SECONDS * fps) + 1):
            now[0] = i / fps
            while pending and pending[0].t <= now[0]:
                rig.events.put(pending.pop(0))
            win.frame([], dt=1.0 / fps if i else 0.0)
        take = win.recorder.toggle()
        return take, rig.engine.period
    finally:
        win.close()


@pytest.mark.parametrize("fps", [30, 144])
def test_the_same_input_gives_the_same_take_at_any_display_rate(xvfb, fps):
    reference, period = _record(60)
    take, _ = _record(fps)
    assert abs(reference.n_frames - SECONDS / period) <= 1  # every engine step, one per 1/60 s
    assert take.n_frames == reference.n_frames
    assert take.coeffs.tobytes() == reference.coeffs.tobytes()  # bit for bit
    np.testing.assert_allclose(take.times, reference.times, atol=1e-9)
    assert np.ptp(take.coeffs[:, 0]) > 0.3  # the faders moved the jaw
