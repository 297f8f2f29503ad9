"""The quick start's window: the real performance on the realistic head, in the real window under Xvfb."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def win(xvfb):
    pygame = pytest.importorskip("pygame")
    from puppet.live.stage import open_stage
    from puppet.studio.window import StudioWindow

    ses = open_stage()  # the embedded default
    ticks = iter(np.arange(0, 10_000, 1 / 60))
    w = StudioWindow(ses.model, ses.new_face, ses.scores, ses.rate, clock=lambda: float(next(ticks)), vsync=False)
    w.pg = pygame
    w.session = ses
    yield w
    w.close()


def _left_face(img: np.ndarray, win) -> np.ndarray:
    r = win.layout.left_face
    x, y, w, h = (int(v) for v in (r.x, r.y, r.w, r.h))
    return img[y : y + h, x : x + w].astype(int)


def test_the_window_opens_on_the_realistic_head_playing_the_real_performance(win):
    assert win.session.model.has_rig and win.session.rate == pytest.approx(60.0)
    win.state.toggle_play()
    first = win.snapshot(dt=1 / 60)
    face = _left_face(first, win)
    skin = (face[..., 0] > face[..., 2] + 25) & (face[..., 0] > 120)
    assert skin.mean() > 0.25  # a lit, skin-coloured face fills much of its half
    later = [win.snapshot(dt=1 / 60) for _ in range(20)][-1]
    assert np.abs(_left_face(later, win) - face).mean() > 0.05  # the performance plays: the face moves


def test_the_papers_view_is_one_key_away(win):
    pg = win.pg
    win.state.playing = False
    surface = _left_face(win.snapshot(), win)
    win.pg.event.post(pg.event.Event(pg.KEYDOWN, key=pg.K_w, mod=0, unicode="w", scancode=0))
    wire = _left_face(win.snapshot(win.pg.event.get()), win)
    assert win.draw_mode == 1
    bright = (wire.min(axis=2) > 170).mean()
    skin = ((wire[..., 0] > wire[..., 2] + 25) & (wire[..., 0] > 120)).mean()
    assert bright > 0.002 and skin < 0.05  # the 39 markers and their wireframe, no surface
    assert np.abs(wire - surface).mean() > 5
    win.draw_mode = 0


def test_the_window_holds_its_frame_rate_by_drawing_the_views_smaller(win):
    from puppet.studio.window import MIN_SCALE, next_scale

    # on software GL (here, llvmpipe) the window draws the rig's level of detail and may scale its face views
    assert win.adaptive and win.left.n_triangles < 0.45 * 50996
    win.adaptive = False  # fixed scales, to compare
    win.state.playing = False
    try:
        win.render_scale = 1.0
        full = _left_face(win.snapshot(), win)
        win.render_scale = 0.5
        half = _left_face(win.snapshot(), win)
    finally:
        win.render_scale, win.adaptive = 1.0, True
    # the same picture, softer: close on average, not identical, and nothing left of the stale target
    assert 0.2 < np.abs(half - full).mean() < 8.0
    assert np.abs(half.mean(axis=(0, 1)) - full.mean(axis=(0, 1))).max() < 4.0
    assert next_scale(1.0, 30.0) == pytest.approx(0.8)  # short of 60: down, at most a fifth at a time
    assert next_scale(0.8, 45.0) == pytest.approx(0.7)
    assert next_scale(0.55, 20.0) == pytest.approx(MIN_SCALE)  # never below the floor
    assert next_scale(0.7, 59.0) == pytest.approx(0.7)  # near the target: holds still
    assert next_scale(0.7, 80.0) == pytest.approx(0.75) and next_scale(1.0, 200.0) == 1.0


def test_a_smaller_view_is_stretched_only_where_the_head_is(win):
    # below full resolution only the rectangle the head can cover is stretched over the window (the rest of the
    # view is the cleared background): the same picture as stretching the whole view, for any camera
    win.adaptive, win.state.playing = False, False
    cam = win.cameras["left"]
    home = (cam.yaw, cam.pitch, cam.distance)
    try:
        win.render_scale = 0.5
        for yaw, pitch, zoom in ((0.0, 0.0, 1.0), (55.0, -20.0, 1.0), (-30.0, 10.0, 0.45)):
            cam.yaw, cam.pitch, cam.distance = home[0] + yaw, home[1] + pitch, home[2] * zoom
            rect_shot = win.snapshot()
            rect = win._head_rect("left", win.left, None, 0.5)
            full = win.viewport("left")
            win._head_rect = lambda side, *rest: win.viewport(side)  # the whole view, as before
            try:
                whole_shot = win.snapshot()
            finally:
                del win._head_rect
            assert np.abs(rect_shot.astype(int) - whole_shot.astype(int)).max() <= 6, (yaw, pitch, zoom)
            x0, y0, w0, h0 = full
            x, y, w, h = rect
            assert x0 <= x and y0 <= y and x + w <= x0 + w0 and y + h <= y0 + h0  # inside the view
            if zoom == 1.0:
                assert w * h < 0.8 * w0 * h0  # and, with the head framed, well short of all of it
    finally:
        cam.yaw, cam.pitch, cam.distance = home
        win.render_scale, win.adaptive = 1.0, True


def test_on_software_gl_the_skin_is_lit_at_its_vertices_and_looks_the_same(win):
    from puppet.render.gl import FaceRenderer

    # the window's level of detail lights the plain surface per vertex (the eyes and lashes stay per pixel):
    # the picture stays the per-pixel one's to within a few levels, almost everywhere
    assert win.left.vertex_light and win.right.vertex_light
    win.state.playing = False
    win.render_scale, win.adaptive = 1.0, False
    own = (win.left, win.right)
    per_pixel = [FaceRenderer(win.ctx, r.model, lod=True, vertex_light=False) for r in own]
    try:
        vertex_lit = _left_face(win.snapshot(), win)
        win.left, win.right = per_pixel
        pixel_lit = _left_face(win.snapshot(), win)
    finally:
        win.left, win.right = own
        win.adaptive = True
        for r in per_pixel:
            r.release()
    diff = np.abs(vertex_lit - pixel_lit).max(axis=2)
    assert 0.02 < diff.mean() < 2.0 and np.percentile(diff, 99) < 24
