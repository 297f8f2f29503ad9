"""The frame loop: fixed rate, the latest value per control, every button edge, bit-identical replays."""

import numpy as np
import pytest

from devices.events import ControlEvent
from puppet.face.model import FaceModel
from puppet.live.engine import Engine
from puppet.live.mapping import parse_mapping

MAP = """
version = 1
[[map]]
control = "f1"
target = "pc1"
output = [-3.0, 3.0]
smoothing = { min_cutoff = 1.5, beta = 0.4 }
[[map]]
control = "f2"
target = "pc2"
output = [-3.0, 3.0]
[[map]]
control = "b"
target = "pc3"
output = [0.0, 2.0]
button = "toggle"
"""


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((300, 5)) * [5, 4, 3, 2, 1] @ rng.standard_normal((5, 30))
    return FaceModel.fit(X, k=5)


def events(seed=0, n=2000, seconds=10.0):
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, seconds, n))
    out = []
    for i, ti in enumerate(t):
        if i % 50 == 0:
            out.append(ControlEvent("box", "b", float(i % 100 == 0), float(ti), "button"))
        else:
            ctl = "f1" if i % 2 else "f2"
            out.append(ControlEvent("box", ctl, float(rng.uniform()), float(ti)))
    return out


def test_replaying_one_log_twice_is_bit_identical(model):
    evs = events()
    a = Engine(model, parse_mapping(MAP), rate=60).replay(evs)
    b = Engine(model, parse_mapping(MAP), rate=60).replay(list(reversed(evs)))  # order of the list is irrelevant
    assert a.dtype == np.float32 and a.shape[1] == model.k
    assert a.shape[0] == int(np.ceil((evs[-1].t - evs[0].t) * 60))
    assert a.tobytes() == b.tobytes()
    assert np.abs(np.diff(a[:, 0])).max() > 0  # it did move


def test_frames_take_the_latest_value_of_a_continuous_control(model):
    eng = Engine(model, parse_mapping(MAP.replace("smoothing = { min_cutoff = 1.5, beta = 0.4 }", "")), rate=60)
    c = eng.step([ControlEvent("box", "f1", 0.0, 0.001), ControlEvent("box", "f1", 1.0, 0.002)], 1 / 60)
    assert c[0] == pytest.approx(3.0)


def test_every_button_edge_counts(model):
    eng = Engine(model, parse_mapping(MAP), rate=60)
    # press, release, press inside one frame: two presses, so the toggle flips on and back off
    evs = [ControlEvent("box", "b", v, 0.001 * (i + 1), "button") for i, v in enumerate([1.0, 0.0, 1.0])]
    c = eng.step(evs, 1 / 60)
    assert c[2] == pytest.approx(0.0)  # two presses: on then off again
    c = eng.step(
        [ControlEvent("box", "b", 0.0, 0.02, "button"), ControlEvent("box", "b", 1.0, 0.021, "button")], 2 / 60
    )
    assert c[2] == pytest.approx(2.0)


def test_undriven_components_stay_at_the_base_and_clamp_applies(model):
    eng = Engine(model, parse_mapping(MAP), rate=60)
    model.set_limits(2.0)
    try:
        c = eng.step([ControlEvent("box", "f2", 1.0, 0.0)], 1 / 60)
        assert c[1] == pytest.approx(2.0)
        assert np.all(c[3:] == 0)
    finally:
        model.set_limits(3.0)


def test_latency_figures(model):
    eng = Engine(model, parse_mapping(MAP), rate=100)
    eng.replay([ControlEvent("box", "f1", 0.5, 0.0), ControlEvent("box", "f1", 0.6, 0.005)], seconds=0.02)
    s = eng.stats.summary()
    assert s["events"] == 2 and s["frames"] == 2
    assert s["max_ms"] == pytest.approx(10.0) and s["median_ms"] == pytest.approx(7.5)


def test_rate_limits(model):
    with pytest.raises(ValueError, match="240"):
        Engine(model, parse_mapping(MAP), rate=500)


def test_run_loop_with_an_injected_clock(model):
    now = [0.0]
    queue = [[ControlEvent("box", "f2", 1.0, 0.0)]]
    eng = Engine(model, parse_mapping(MAP), rate=60)
    frames = []

    def sleep(dt):
        now[0] += dt

    eng.run(lambda: queue.pop() if queue else [], seconds=0.5, on_frame=lambda t, c, _used: frames.append((t, c[1])),
            clock=lambda: now[0], sleep=sleep)  # fmt: skip
    assert len(frames) == 30
    assert frames[0][1] == pytest.approx(3.0) and frames[-1][1] == pytest.approx(3.0)
    np.testing.assert_allclose(np.diff([t for t, _ in frames]), 1 / 60)


def test_an_event_log_replays_bit_identically(model, tmp_path):
    import json

    from devices.replay import read_log

    log = tmp_path / "take.jsonl"
    log.write_text("".join(json.dumps(e.to_json()) + "\n" for e in events(seed=3)))
    runs = [Engine(model, parse_mapping(MAP), rate=120).replay(read_log(log)) for _ in range(2)]
    assert runs[0].tobytes() == runs[1].tobytes()


@pytest.mark.parametrize("display_hz", [30.0, 60.0, 144.0, 47.3])
def test_the_engine_owns_the_clock_whatever_the_display_rate(model, display_hz):
    """Advancing by real elapsed time at any display rate makes the same steps, bit for bit, as a replay of the
    same timestamped events: several steps in a slow frame, none in a fast one, each with the true period."""
    evs = sorted(events(seed=5), key=lambda e: e.t)
    t0, end = evs[0].t, evs[-1].t
    reference = Engine(model, parse_mapping(MAP), rate=60).replay(evs, t0=t0 - 1 / 60)
    eng = Engine(model, parse_mapping(MAP), rate=60)
    steps, j, now = [], 0, t0
    per_frame = []
    while len(steps) < len(reference):
        batch = []
        while j < len(evs) and evs[j].t <= now:
            batch.append(evs[j])
            j += 1
        made = eng.advance(batch, now)
        per_frame.append(len(made))
        steps.extend(c.copy() for _, c, _ in made)
        now += 1.0 / display_hz
    assert np.stack(steps[: len(reference)]).tobytes() == reference.tobytes()
    if display_hz < 60:
        assert max(per_frame) >= 2  # a slow display frame runs several engine steps
    elif display_hz > 60:
        assert 0 in per_frame  # a fast one runs none
    else:  # a frame that falls right on a step's time runs it at the next frame, once the clock is past it
        assert set(per_frame) <= {0, 1, 2} and np.mean(per_frame) == pytest.approx(1.0, abs=0.05)
    assert end > t0


def test_a_stall_skips_no_step_of_a_recording_but_does_of_a_display(model):
    # the headless loop (a recording) makes every step after a 1 s stall; a display may skip them
    now = [0.0]
    stalled = [False]
    eng = Engine(model, parse_mapping(MAP), rate=240)
    frames = []

    def sleep(dt):
        now[0] += dt

    def on_frame(t, _c, _used):
        frames.append(t)
        if len(frames) == 100 and not stalled[0]:
            stalled[0] = True
            now[0] += 1.0  # the process was descheduled for a second

    eng.run(lambda: [], seconds=2.0, on_frame=on_frame, clock=lambda: now[0], sleep=sleep)
    assert len(frames) == 480
    np.testing.assert_allclose(np.diff(frames), 1 / 240)
    assert eng.stats.late_frames > 200  # the caught-up steps are late, and counted
    display = Engine(model, parse_mapping(MAP), rate=240)
    display.advance([], 0.0)
    skipped = display.advance([], 1.0)  # the default catch-up skips what is over MAX_CATCH_UP behind
    assert len(skipped) < 240 * 0.3
