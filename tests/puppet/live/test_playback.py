"""Playback of a coefficient track at its own rate, stepped by the caller's time."""

import numpy as np

from puppet.live.playback import Playback, playback_frames


def test_playback_steps_by_the_callers_time_and_stops_at_the_end_without_looping():
    pb = Playback(np.arange(10, dtype=np.float32).reshape(10, 1), rate=10.0, playing=True, loop=False)
    pb.tick(0.35)
    assert pb.frame == 3 and pb.current()[0] == 3
    pb.tick(5.0)
    assert pb.frame == 9 and not pb.playing
    pb.step(-4)
    assert pb.frame == 5 and not pb.playing


def test_playback_frames_match_the_window_steps():
    scores = np.arange(30, dtype=np.float32).reshape(30, 1)
    out = playback_frames(scores, rate=15.0, fps=30.0, seconds=1.0)
    assert out.shape == (30, 1)
    np.testing.assert_array_equal(out[:, 0], np.repeat(np.arange(15), 2))
