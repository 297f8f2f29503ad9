"""Recording in the real window under Xvfb: count-in, a take, an overdub pass of the mapped components, undo."""

from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture
def win(xvfb):
    from puppet.live.rig import LiveRig
    from puppet.live.stage import open_stage
    from puppet.resources import synthetic_capture_path
    from puppet.studio.window import StudioWindow

    ses = open_stage(synthetic_capture_path())
    rig = LiveRig(
        ses.model,
        [f"sim://{ROOT / 'mappings' / 'sim_demo.toml'}"],
        ROOT / "mappings" / "sim_default.toml",
        wait=True,
    )
    w = StudioWindow(ses.model, ses.new_face, ses.scores, ses.rate, vsync=False, rig=rig)
    yield w
    w.close()


def key(win, k, mod=0):
    pg = win.pygame
    return [pg.event.Event(pg.KEYDOWN, key=k, mod=mod, unicode="", scancode=0)]


def frames(win, n, dt=1 / 30):
    for _ in range(n):
        win.snapshot(dt=dt)


def test_record_a_take_then_overdub_and_undo(win):
    import time

    pg = win.pygame
    win.state.toggle_play()
    deadline = time.monotonic() + 5
    while not win.rig.active[:3].all() and time.monotonic() < deadline:
        win.snapshot(dt=1 / 30)
    win.snapshot(key(win, pg.K_r))
    assert win.recorder.state == "countin"
    frames(win, 44)  # 1.47 s: still counting in (3 beats of 0.5 s)
    assert win.recorder.state == "countin" and win.recorder.beats_left() == 1
    frames(win, 2)
    assert win.recorder.state == "recording"
    steps0 = win.rig.engine.stats.frames
    frames(win, 60)
    win.snapshot(key(win, pg.K_r))
    steps = win.rig.engine.stats.frames - steps0
    take = win.recorder.take
    assert win.recorder.state == "idle" and take is not None
    # the take is the engine's steps while it recorded (60 Hz on the real clock), not the window's frames
    assert steps - 2 <= take.n_frames <= steps + 1 and take.n_frames > 10
    assert np.all(np.diff(take.times) > 0)
    assert take.metadata["model_sha256"] == win.model.hash()
    assert take.metadata["mapping"]["path"].endswith("sim_default.toml")
    assert win.state.playback.n_frames == take.n_frames  # the window now plays the take
    first = take.coeffs.copy()

    # a pass over the take: the sim mapping drives pc1-pc3, so pc4-pc6 must stay bit for bit
    win.state.playback.seek(0)
    win.snapshot(key(win, pg.K_r))
    frames(win, 46)
    assert win.recorder.state == "recording" and win.state.playback.playing
    frames(win, 40)
    win.snapshot(key(win, pg.K_r))
    second = win.recorder.take.coeffs
    assert len(win.recorder.stack.layers) == 1
    assert second[:, 3:].tobytes() == first[:, 3:].tobytes()
    assert not np.array_equal(second[:, :3], first[:, :3])
    # undo the pass: exactly the first take again
    win.snapshot(key(win, pg.K_z, pg.KMOD_CTRL))
    assert win.recorder.take.coeffs.tobytes() == first.tobytes()


def test_punch_range_and_loop_keys(win):
    pg = win.pygame
    win.state.playback.seek(30)
    win.snapshot(key(win, pg.K_i))
    win.state.playback.seek(60)
    win.snapshot(key(win, pg.K_o))
    assert win.recorder.punch == pytest.approx((2.0, 4.0))
    win.snapshot(key(win, pg.K_p))
    assert win.recorder.punch is None
    loop = win.state.playback.loop
    win.snapshot(key(win, pg.K_l))
    assert win.state.playback.loop is not loop


def test_clicking_the_timeline_scrubs(win):
    pg = win.pygame
    t = win.layout.timeline
    x = t.x + 0.5 * t.w
    win.snapshot([pg.event.Event(pg.MOUSEBUTTONDOWN, pos=(int(x), int(t.y + 5)), button=1),
                  pg.event.Event(pg.MOUSEBUTTONUP, pos=(int(x), int(t.y + 5)), button=1)])  # fmt: skip
    n = win.state.playback.n_frames
    assert abs(win.state.playback.frame - n / 2) <= 2


def test_recordings_go_to_the_take_library_as_they_are_made(xvfb, tmp_path):
    from puppet.live.stage import open_stage
    from puppet.resources import synthetic_capture_path
    from puppet.studio.window import StudioWindow
    from puppet.takes.journal import load_take, read_journal
    from puppet.takes.library import TakeLibrary

    ses = open_stage(synthetic_capture_path())
    w = StudioWindow(ses.model, ses.new_face, ses.scores, ses.rate, vsync=False, library=tmp_path / "takes")
    try:
        pg = w.pygame
        w.state.toggle_play()
        w.snapshot(key(w, pg.K_r))
        frames(w, 46)
        frames(w, 30)
        lib = TakeLibrary(tmp_path / "takes")
        [info] = lib.list()
        assert info.state == "recording"  # the journal is open and being written while recording
        w.snapshot(key(w, pg.K_r))
        [info] = lib.list()
        assert info.state == "complete"
        saved = load_take(info.path)
        take, complete, _ = read_journal(info.path)
        assert complete and saved.coeffs.tobytes() == w.recorder.take.coeffs.tobytes()
        assert saved.metadata["model_sha256"] == ses.model.hash() and saved.slate == info.slate
    finally:
        w.close()
