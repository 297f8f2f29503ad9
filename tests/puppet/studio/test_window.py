"""The real studio window under Xvfb, driven by pygame events and read back from the screen."""

from __future__ import annotations

import numpy as np
import pytest

from puppet.capture.layout import DEFAULT_LAYOUT


@pytest.fixture(scope="module")
def win(xvfb, tmp_path_factory):
    pygame = pytest.importorskip("pygame")
    from puppet.live.stage import open_stage
    from puppet.resources import synthetic_capture_path
    from puppet.studio.window import StudioWindow

    ses = open_stage(synthetic_capture_path())
    ticks = iter(np.arange(0, 10_000, 1 / 60))
    w = StudioWindow(
        ses.model,
        ses.new_face,
        ses.scores,
        ses.rate,
        face_path=tmp_path_factory.mktemp("face") / "edited.npz",
        clock=lambda: float(next(ticks)),
        vsync=False,
    )
    w.pg = pygame
    yield w
    w.close()


def post(win, *events):
    for kind, attrs in events:
        win.pg.event.post(win.pg.event.Event(kind, **attrs))
    return win.pg.event.get()


def key(win, k, mod=0):
    pg = win.pg
    return post(win, (pg.KEYDOWN, {"key": k, "mod": mod, "unicode": "", "scancode": 0}))


def drag(win, start, end, steps=6, button=1):
    pg = win.pg
    evs = [(pg.MOUSEBUTTONDOWN, {"pos": start, "button": button})]
    for t in np.linspace(0, 1, steps)[1:]:
        p = (int(start[0] + t * (end[0] - start[0])), int(start[1] + t * (end[1] - start[1])))
        evs.append((pg.MOUSEMOTION, {"pos": p, "rel": (0, 0), "buttons": (1, 0, 0)}))
    evs.append((pg.MOUSEBUTTONUP, {"pos": end, "button": button}))
    return post(win, *evs)


def patch(img, xy, r=12):
    x, y = int(round(xy[0])), int(round(xy[1]))
    return img[max(y - r, 0) : y + r, max(x - r, 0) : x + r].astype(np.int32)


def names_idx(*names):
    return [DEFAULT_LAYOUT.names.index(n) for n in names]


def test_both_faces_are_drawn(win):
    win.snapshot(key(win, win.pg.K_0))
    img = win.snapshot()
    assert img.shape == (720, 1280, 3)
    for rect in (win.layout.left_face, win.layout.right_face):
        x, y = rect.center
        region = img[int(y) - 150 : int(y) + 150, int(x) - 100 : int(x) + 100].astype(int)
        # skin is far redder than the blue-grey background
        skin = (region[..., 0] - region[..., 2]) > 40
        assert skin.mean() > 0.3


def test_dragging_slider_one_opens_the_mouth_and_not_the_forehead(win):
    win.snapshot(key(win, win.pg.K_0))
    before = win.snapshot()
    mouth = win.marker_pixels("left")[names_idx("LIP_LOWER_C", "CHIN_UPPER")]
    brow = win.marker_pixels("left")[names_idx("FOREHEAD_C")]
    track = win.layout.track(0)
    y = track.y + track.h / 2
    after = win.snapshot(drag(win, (int(track.x + track.w / 2), int(y)), (int(track.x + track.w - 2), int(y))))
    c = win.coefficients()
    assert c[0] > 2.5 and np.all(c[1:] == 0)
    assert not np.isnan(win.state.overrides[0])
    changed = [np.abs(patch(after, p) - patch(before, p)).mean() for p in mouth]
    assert max(changed) > 10
    assert np.abs(patch(after, brow[0]) - patch(before, brow[0])).mean() < 1.0
    # the right-hand face (the fox) opens its mouth too
    fox_mouth = win.marker_pixels("right")[names_idx("LIP_LOWER_C")][0]
    win.snapshot(key(win, win.pg.K_0))
    closed = win.marker_pixels("right")[names_idx("LIP_LOWER_C")][0]
    assert fox_mouth[1] > closed[1] + 10  # lower lip lower on screen


def test_keys_play_step_reset_and_help(win):
    pg = win.pg
    win.snapshot(key(win, pg.K_HOME))
    win.state.release()
    assert win.state.playback.frame == 0
    win.snapshot(key(win, pg.K_SPACE))
    assert win.state.playback.playing
    for _ in range(30):
        win.snapshot(dt=1 / 30)
    assert win.state.playback.frame == 15  # one second at the capture's 15 fps
    np.testing.assert_array_equal(win.coefficients(), win.model.clamp(win.state.playback.scores[15]))
    win.snapshot(key(win, pg.K_SPACE))
    win.snapshot(key(win, pg.K_RIGHT))
    assert win.state.playback.frame == 16 and not win.state.playback.playing
    win.snapshot(key(win, pg.K_0))
    assert np.all(win.coefficients() == 0)
    plain = win.snapshot()
    helped = win.snapshot(key(win, pg.K_h))
    assert win.show_help
    assert np.abs(helped.astype(int) - plain.astype(int)).mean() > 2
    win.snapshot(key(win, pg.K_F1))
    assert not win.show_help


def test_edit_mode_drags_a_mean_marker_with_its_mirror_and_undo(win):
    pg = win.pg
    win.snapshot(key(win, pg.K_0))
    win.snapshot(key(win, pg.K_e))
    assert win.edit_mode and win.edit_component is None
    m, mirror = names_idx("BROW_OUT_L", "BROW_OUT_R")
    before = win.editor.mean.copy()
    start = win.marker_pixels("right")[m]
    win.snapshot(drag(win, (int(start[0]), int(start[1])), (int(start[0]), int(start[1]) - 30)))
    after = win.editor.mean
    moved = after[m] - before[m]
    assert moved[1] > 3  # up on screen is +y
    np.testing.assert_allclose(after[mirror] - before[mirror], moved * [-1, 1, 1], atol=1e-9)
    win.snapshot(key(win, pg.K_z, pg.KMOD_CTRL))
    np.testing.assert_array_equal(win.editor.mean, before)
    win.snapshot(key(win, pg.K_e))


def test_save_and_load_the_new_face(win):
    pg = win.pg
    win.snapshot(key(win, pg.K_e))
    m = names_idx("NOSE_TIP")[0]
    start = win.marker_pixels("right")[m]
    win.snapshot(drag(win, (int(start[0]), int(start[1])), (int(start[0]), int(start[1]) + 20)))
    edited = win.editor.mean.copy()
    win.snapshot(key(win, pg.K_s, pg.KMOD_CTRL))
    assert win.face_path.is_file()
    win.snapshot(key(win, pg.K_z, pg.KMOD_CTRL))
    assert not np.array_equal(win.editor.mean, edited)
    win.snapshot(key(win, pg.K_o, pg.KMOD_CTRL))
    np.testing.assert_array_equal(win.editor.mean, edited)
    win.snapshot(key(win, pg.K_e))
