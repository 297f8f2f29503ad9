"""The face views' resolution on software GL: drawn smaller only where that is measured to pay."""

from __future__ import annotations

import pytest

from puppet.studio.window import MIN_SCALE, ScaleGovernor


def settle(fps_at, steps: int = 60, start: float = 1.0) -> list[float]:
    """The scales a governor goes through on a machine whose frame rate at each scale is ``fps_at(scale)``."""
    gov, scale, seen = ScaleGovernor(), start, []
    for _ in range(steps):
        scale = gov.step(scale, fps_at(scale))
        seen.append(scale)
    return seen


def test_where_the_pixels_cost_it_draws_smaller_until_the_target_holds():
    seen = settle(lambda s: 24.0 / (s * s))  # all of a frame goes with the pixels: 24 fps at full size
    assert seen[-1] == pytest.approx(0.65) and 24.0 / seen[-1] ** 2 >= 0.9 * 60  # where next_scale holds
    assert seen[-10:] == [seen[-1]] * 10
    seen = settle(lambda s: 10.0 / (s * s))  # too slow even at the floor: the floor
    assert seen[-1] == pytest.approx(MIN_SCALE)


def test_where_drawing_smaller_does_not_pay_it_keeps_the_full_picture():
    # the triangles' cost, not the pixels': every scale as fast (a little slower smaller, the stretch)
    seen = settle(lambda s: 50.0 + 3.0 * s, steps=200)
    assert seen[-1] == 1.0
    assert sum(s == 1.0 for s in seen) > 0.85 * len(seen)  # a short look down now and then
    assert {round(s, 2) for s in seen} <= {
        1.0,
        0.95,
        MIN_SCALE,
    }  # one step down, then the floor, each measured no faster


def test_where_only_the_floor_pays_it_finds_the_floor():
    # llvmpipe's case: the stretch of a smaller view costs a fixed 3 ms, the heads' pixels 9 ms at full size
    def fps_at(s: float) -> float:
        return 1000.0 / (9.5 + 9.0 * s * s + (3.0 if s < 1.0 else 0.0))

    assert fps_at(0.95) < fps_at(1.0) < 60.0 < fps_at(MIN_SCALE)
    seen = settle(fps_at, steps=200)
    assert seen[-1] == MIN_SCALE and sum(s == MIN_SCALE for s in seen) > 0.9 * len(seen)


def test_a_faster_machine_goes_back_up_and_a_slower_one_down_again():
    gov, scale = ScaleGovernor(), 1.0
    for _ in range(30):
        scale = gov.step(scale, 30.0 / (scale * scale))
    assert scale < 0.8
    for _ in range(60):  # the load went away: 100 fps at any scale
        scale = gov.step(scale, 100.0)
    assert scale == 1.0
