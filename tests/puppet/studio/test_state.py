"""The studio's state (playback under the sliders, overrides, the clamp) and the window's geometry, without a
display."""

import numpy as np
import pytest

from puppet.face.model import FaceModel
from puppet.live.playback import Playback
from puppet.studio.state import StudioState
from puppet.studio.ui import Layout


@pytest.fixture
def state():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((200, 4)) @ rng.standard_normal((4, 12))
    model = FaceModel.fit(X, k=4)
    scores = model.project(X).astype(np.float32)
    return StudioState(model, Playback(scores, rate=15.0))


def test_playback_follows_injected_time_and_loops(state):
    pb = state.playback
    state.toggle_play()
    for _ in range(60):
        state.tick(1 / 60)
    assert pb.frame == 15
    for _ in range(60 * 13):
        state.tick(1 / 60)
    assert pb.frame == (15 * 14) % 200  # wrapped after 200 frames
    pb.loop = False
    pb.seek(198)
    state.tick(1.0)
    assert pb.frame == 199 and not pb.playing


def test_sliders_hold_components_and_release(state):
    state.playback.seek(10)
    state.set_slider(1, 2.0)
    c = state.raw()
    assert c[1] == 2.0
    np.testing.assert_array_equal(np.delete(c, 1), np.delete(state.playback.scores[10], 1))
    state.set_slider(0, 99.0)
    assert state.raw()[0] == state.limits[0]
    state.release(1)
    assert state.raw()[1] == state.playback.scores[10][1]
    state.reset_to_mean()
    assert np.all(state.coefficients() == 0) and not state.playback.playing


def test_shown_coefficients_are_clamped(state):
    state.model.set_limits(3.0, max_norm=2.0)
    for i in range(4):
        state.set_slider(i, 3.0)
    c = state.coefficients()
    assert np.linalg.norm(c) <= 2.0 + 1e-5
    state.clamp = False
    assert np.linalg.norm(state.coefficients()) == pytest.approx(6.0)


def test_slider_geometry_round_trips():
    lay = Layout(1280, 720, 6)
    for i in range(6):
        t = lay.track(i)
        assert lay.slider_at(t.x + 5, t.y + 2) == i
        for v in (-3.0, -1.0, 0.0, 2.5):
            assert lay.slider_value(i, lay.value_x(i, v, 3.0), 3.0) == pytest.approx(v)
    assert lay.slider_at(600, 300) is None
    assert lay.face_at(*lay.left_face.center) == "left"
    assert lay.face_at(*lay.right_face.center) == "right"
    assert lay.left_face.w == lay.right_face.w
