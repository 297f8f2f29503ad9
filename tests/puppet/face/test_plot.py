"""``analyze --plot``: each view says which way the face looks and names its axes, and its limits hold every arrow's
tip, so that no arrow is clipped at the panel's edge."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from puppet.face.plot import LIMIT_MARGIN, view_limits


@functools.lru_cache(maxsize=1)
def _model():
    from puppet.capture.formats import read_capture
    from puppet.face.fit import build_model
    from puppet.resources import synthetic_capture_path

    model, _ = build_model(read_capture(synthetic_capture_path()))
    return model


@pytest.fixture(scope="module")
def figure():
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    from puppet.face.plot import model_figure

    fig = model_figure(_model(), 4)
    fig.canvas.draw()  # the layout done, as when it is saved
    yield fig
    plt.close(fig)


def _views(fig):
    """The axes that draw the face: those with arrows (a quiver), with the arrows' tails and vectors."""
    from matplotlib.quiver import Quiver

    out = []
    for ax in fig.axes:
        for q in ax.collections:
            if isinstance(q, Quiver):
                out.append((ax, np.asarray(q.X), np.asarray(q.Y), np.asarray(q.U), np.asarray(q.V)))
    return out


def test_the_limits_hold_every_arrows_tip_with_a_margin(figure):
    views = _views(figure)
    assert len(views) == 8  # four components, front and side
    big = 0
    for ax, x, y, u, v in views:
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        pad = 0.5 * LIMIT_MARGIN * max(x1 - x0, y1 - y0) / (1 + 2 * LIMIT_MARGIN)
        for px, py in ((x, y), (x + u, y + v)):  # the markers and the arrows' tips
            assert (px >= x0 + pad).all() and (px <= x1 - pad).all(), ax.get_xlabel()
            assert (py >= y0 + pad).all() and (py <= y1 - pad).all(), ax.get_xlabel()
        # the equal aspect kept the limits (the box was fitted to them, not the limits to the box)
        ends_x = np.concatenate([x, x + u])
        big = max(big, float(np.abs(u).max()))
        assert x0 <= ends_x.min() and ends_x.max() <= x1
    assert big > 0


def test_each_view_says_which_way_the_face_looks(figure):
    views = _views(figure)
    fronts = [ax for ax, *_ in views if "front view" in ax.get_xlabel()]
    sides = [ax for ax, *_ in views if "side view" in ax.get_xlabel()]
    assert len(fronts) == len(sides) == 4
    for ax in fronts:
        words = ax.get_xlabel()
        assert "the face looks at you" in words and "its left \u2192" in words and "arrows: +1 sigma" in words
    for ax in sides:
        words = ax.get_xlabel()
        assert "the face looks right \u2192" in words and "forward \u2192" in words
    for ax, *_ in views:
        assert ax.yaxis.label.get_text() == "up \u2192" and ax.yaxis.label.get_rotation() == 90
    texts = [t.get_text() for ax, *_ in views for t in (ax.xaxis.label, ax.yaxis.label, ax.title)]
    assert all(t.get_visible() for ax, *_ in views for t in (ax.xaxis.label, ax.yaxis.label))
    assert any("PC1" in t for t in texts)


def test_view_limits_contain_points_and_tips():
    pts = np.array([[0.0, 0.0], [10.0, 5.0]])
    arrows = np.array([[-4.0, 0.0], [0.0, 8.0]])
    (x0, x1), (y0, y1) = view_limits(pts, arrows, margin=0.1)
    span = 14.0  # x from -4 to 10; y from 0 to 13
    assert (x0, x1) == pytest.approx((-4 - 0.1 * span, 10 + 0.1 * span))
    assert (y0, y1) == pytest.approx((0 - 0.1 * span, 13 + 0.1 * span))


def test_plot_model_writes_the_picture(tmp_path):
    pytest.importorskip("matplotlib")
    from PIL import Image

    from puppet.face.plot import plot_model

    out = plot_model(_model(), tmp_path / "pcs.png")
    with Image.open(out) as im:
        assert im.format == "PNG" and im.size[0] > 1000
