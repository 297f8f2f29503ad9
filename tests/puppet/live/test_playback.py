"""Playback of a coefficient track at its own rate, stepped by the caller's time."""

import numpy as np

from puppet.live.playback import Playback, playback_frames


def test_playback_steps_by_the_callers_time_and_stops_at_the_end_without_looping():
    pb = Playback(np.arange(10, dtype=np.float32).reshape(10, 1), rate=10.0, playing=True, loop=False)
    pb.tick(0.35)
    assert pb.frame == 3 and pb.current()[0] == np.float32(3.5)  # half way to frame 4
    pb.tick(5.0)
    assert pb.frame == 9 and not pb.playing
    pb.step(-4)
    assert pb.frame == 5 and not pb.playing


def test_playback_frames_move_in_every_frame_between_capture_frames():
    """A 15 fps capture in a 30 fps video: every frame differs (no repeats), the even ones are the capture's own
    frames exactly and the odd ones lie between their neighbours (a straight track stays straight)."""
    scores = np.arange(30, dtype=np.float32).reshape(30, 1)
    out = playback_frames(scores, rate=15.0, fps=30.0, seconds=1.0)
    assert out.shape == (30, 1)
    assert np.all(np.diff(out[:, 0]) != 0)
    np.testing.assert_allclose(out[0::2, 0], np.arange(15), atol=1e-5)
    np.testing.assert_allclose(out[1:-1:2, 0], np.arange(14) + 0.5, atol=1e-5)
    curved = np.sin(np.arange(60) / 4.0).astype(np.float32)[:, None]
    fine = playback_frames(curved, rate=15.0, fps=60.0, seconds=3.0)[:, 0]
    t = np.arange(len(fine)) / 60.0
    assert np.max(np.abs(fine - np.sin(t * 15.0 / 4.0))) < 0.01  # cubic in-betweens follow the motion


def test_paused_or_stepped_playback_shows_the_frame_itself():
    scores = np.sin(np.arange(20, dtype=np.float32))[:, None]
    pb = Playback(scores, rate=10.0, playing=True)
    pb.tick(0.25)
    assert pb.frame == 2 and pb.current()[0] != scores[2, 0]
    pb.playing = False
    assert pb.current()[0] == scores[2, 0]
    pb.step(1)
    assert pb.current()[0] == scores[3, 0]
