"""The compiled steady frame (puppet/live/_frame.c): once a mapping is steady it computes the frames in place of
the generated scalar Python, and must give the same coefficients bit for bit, on random mappings that use
every feature it takes (curves, exponents, points, input ranges, inverts, deadzones, bipolar inputs, One Euro
with and without its speed term, poses, add and max combining, overflow, buttons with attack and release,
toggles, encoders, x/y sticks in a circle), through resets, a new frame period and frames that need the general
way."""

import math
import re
import sys

import numpy as np
import pytest

from devices.events import ControlEvent
from puppet.face.model import FaceModel
from puppet.live.engine import Engine
from puppet.live.evaluator import NATIVE, MappingState
from puppet.live.mapping import parse_mapping
from tests.puppet.live.test_paths import DT, POSES, K, fader_box, random_events, random_mapping, shaping_lines

pytestmark = pytest.mark.skipif(not NATIVE, reason="the compiled frame is not built in this install")


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((300, K)) * np.linspace(5, 1, K) @ rng.standard_normal((K, 40))
    return FaceModel.fit(X, k=K)


def native_mapping(seed: int, n: int, combine: str = "add", devices: bool = False, pickup: bool = False) -> str:
    """A mapping of ``n`` continuous controls drawing on every feature the compiled frame takes."""
    rng = np.random.default_rng(seed)
    parts = ["version = 1", f'combine = "{combine}"', POSES]
    for i in range(n):
        target = f"pc{rng.integers(1, K + 1)}" if rng.uniform() < 0.75 else f"pose:{rng.choice(['smile', 'wide'])}"
        name = f"c{i}" if rng.uniform() < 0.9 else f"c{rng.integers(0, max(i, 1))}"  # some drive two channels
        e = ["[[map]]", f'control = "{name}"', f'target = "{target}"']
        if rng.uniform() < 0.25:  # a bipolar input (a stick axis)
            lo, hi = -float(rng.uniform(0.5, 2.0)), float(rng.uniform(0.5, 2.0))
        else:
            lo = float(rng.choice([0.0, 0.0, rng.uniform(-3, 3)]))
            hi = lo + float(rng.choice([1.0, rng.uniform(0.2, 4.0)]))
        if rng.uniform() < 0.15:
            lo, hi = hi, lo
        e.append(f"input = [{lo!r}, {hi!r}]")
        e += shaping_lines(rng)
        if rng.uniform() < 0.7:
            beta = float(rng.choice([0.0, rng.uniform(0.01, 1.0)]))
            e.append(f"smoothing = {{ min_cutoff = {float(rng.uniform(0.5, 3.0))!r}, beta = {beta!r} }}")
        if pickup and rng.uniform() < 0.2:  # can keep the state from ever being steady
            e.append('takeover = "pickup"')
        if devices and rng.uniform() < 0.3:
            e.append('device = "padA"')
        parts.append("\n".join(e))
    return "\n\n".join(parts) + "\n"


def events_for(seed: int, n: int, frames: int, every: bool = True) -> list[ControlEvent]:
    """Every control every frame (the fast way in) or some of them, values past the ends now and then, from
    two devices; a few frames with a NaN, an infinity, an unmapped control, a button edge, an integer."""
    rng = np.random.default_rng(seed)
    out = []
    for f in range(frames):
        t = f * DT + 0.001
        for i in range(n):
            if every or rng.uniform() < 0.4:
                dev = "padA" if rng.uniform() < 0.8 else "padB"
                out.append(ControlEvent(dev, f"c{i}", float(rng.uniform(-3.5, 4.5)), t))
        odd = f % 17
        if odd == 5:
            out.append(ControlEvent("padA", f"c{f % n}", [math.nan, math.inf, -math.inf][f % 3], t))
        elif odd == 9:
            out.append(ControlEvent("padA", "unmapped", 0.25, t))
        elif odd == 12:
            out.append(ControlEvent("padA", f"c{f % n}", 1.0, t, "button"))
        elif odd == 14:
            out.append(ControlEvent("padA", f"c{f % n}", int(rng.integers(-1, 3)), t))
    return out


def replay_both(model, text: str, events, seconds: float, rate: float = 60.0, **kw):
    m = parse_mapping(text, "random.toml", K)
    fast = Engine(model, m, rate=rate, native=True, **kw)
    slow = Engine(model, m, rate=rate, native=False, **kw)
    a = fast.replay(events, t0=0.0, seconds=seconds)
    b = slow.replay(events, t0=0.0, seconds=seconds)
    return fast, slow, a, b


@pytest.mark.parametrize("seed", range(16))
def test_the_compiled_frame_is_the_generated_python_bit_for_bit(model, seed):
    n = [3, 8, 20, 45][seed % 4]
    text = native_mapping(seed, n, "max" if seed % 3 == 2 else "add", devices=seed % 5 == 4, pickup=seed == 15)
    events = events_for(seed, n, 180, every=seed % 2 == 0)
    fast, slow, a, b = replay_both(model, text, events, 3.0)
    assert fast.state.native and not slow.state.native
    assert fast.state.path == "scalar"
    assert np.isfinite(a).all() and np.abs(a).max() > 0
    assert a.tobytes() == b.tobytes()
    assert fast.stats.nonfinite == slow.stats.nonfinite
    if seed != 15:  # steady: the compiled frame ran
        assert fast.state.steady and fast.state._impl.native is not None
    np.testing.assert_array_equal(fast.state.evaluate(DT), slow.state.evaluate(DT))  # unclamped, too


def test_a_steady_fader_box_runs_compiled_and_agrees(model):
    n = 64
    events = events_for(3, n, 120)
    fast, slow, a, b = replay_both(model, fader_box(n), events, 2.0)
    assert fast.state.steady and fast.state._impl.native is not None
    assert fast.state.frame_events == fast.state._impl.native.fstable
    assert a.tobytes() == b.tobytes()


def test_the_clamp_bites_the_same(model):
    """Limits tight enough that the box and the ball both bite, then loosened (a new Limits object)."""
    lim = model.limits.copy()
    model.set_limits(lim * 0.3, max_norm=1.2)
    try:
        events = events_for(4, 8, 90)
        fast, slow, a, b = replay_both(model, fader_box(8), events, 1.5)
        assert a.tobytes() == b.tobytes()
        model.set_limits(lim * 2.0, max_norm=50.0)
        later = [ControlEvent(ev.device, ev.control, ev.value, ev.t + 1.5, ev.kind) for ev in events]
        c = np.array([fast.step([ev], ev.t) for ev in later])
        d = np.array([slow.step([ev], ev.t) for ev in later])
        assert c.tobytes() == d.tobytes()
        assert np.abs(a).max() < np.abs(c).max()  # the looser limits did apply
    finally:
        model.set_limits(lim)


def test_a_new_period_and_a_reset_hand_the_filters_over(model):
    text = native_mapping(7, 12)
    m = parse_mapping(text, "random.toml", K)
    states = [MappingState(m, K, native=True), MappingState(m, K, native=False)]
    rng = np.random.default_rng(7)
    outs: list[list[np.ndarray]] = [[], []]
    for f in range(300):
        latest = {("padA", f"c{i}"): float(rng.uniform(-1, 2)) for i in range(12) if rng.uniform() < 0.7}
        dt = DT if f < 100 else (1 / 144 if f < 200 else 1 / 30)
        if f == 250:
            current = rng.uniform(-1, 1, K)
            for st in states:
                st.reset(current)
        for st, out in zip(states, outs, strict=True):
            st.feed_latest(latest)
            out.append(st.evaluate(dt))
    assert states[0]._impl.native is not None
    np.testing.assert_array_equal(np.array(outs[0]), np.array(outs[1]))


def test_an_overflow_gives_the_base_as_the_python_does(model):
    big = 'control = "big"\ntarget = "pc1"\noutput = [0.0, 1e6]\npoints = [[0.0, 0.0], [1.0, 1e305]]\n'
    text = (
        "version = 1\n[[map]]\n"
        + big
        + "".join(f'[[map]]\ncontrol = "f{i}"\ntarget = "pc{i + 2}"\n' for i in range(3))
    )
    m = parse_mapping(text)
    engines = [Engine(model, m, native=True), Engine(model, m, native=False)]
    evs = [ControlEvent("box", "big", 0.9, 0.001)] + [ControlEvent("box", f"f{i}", 0.7, 0.001) for i in range(3)]
    for eng in engines:
        eng.base = np.full(K, 0.25)
    for step in range(5):
        c, d = (eng.step(evs, (step + 1) * DT) for eng in engines)
        assert c.tobytes() == d.tobytes() and c[0] == np.float32(0.25)
    assert engines[0].state._impl.native is not None
    assert engines[0].stats.nonfinite_coefficients == 5 == engines[1].stats.nonfinite_coefficients


def test_the_compiled_frame_holds_no_references_it_should_not(model):
    """Frames taken, refused (a NaN) and run again leave every event value referenced by the raw values alone,
    and the events list as it was."""
    eng = Engine(model, parse_mapping(fader_box(8)))
    values = [0.5 + i / 100 for i in range(8)]
    frame = [ControlEvent("box", f"c{i}", values[i], 0.0) for i in range(8)]
    for f in range(3):
        eng.step(frame, (f + 1) * DT)
    assert eng.state._impl.native is not None
    run, lim = eng.state.frame_events, eng._limits
    bad = frame + [ControlEvent("box", "c0", math.nan, 0.0)]
    before = [sys.getrefcount(v) for v in values], sys.getrefcount(frame), sys.getrefcount(bad)
    for _ in range(2000):
        assert run(frame, lim) is not None
        assert run(bad, lim) is None  # refused: nothing taken
    assert ([sys.getrefcount(v) for v in values], sys.getrefcount(frame), sys.getrefcount(bad)) == before


@pytest.mark.parametrize("seed", range(12))
def test_buttons_encoders_and_circles_run_compiled_the_same(model, seed):
    """test_paths' random mappings (buttons with attack and release, toggles, encoders, x/y sticks limited to
    the circle, poses, device filters), pick-up left out so that the state becomes steady."""
    n = [4, 9, 16, 40][seed % 4]
    text, controls = random_mapping(200 + seed, n, combine="max" if seed % 3 == 2 else "add")
    text = re.sub(r'takeover = "pickup"\n', "", text)
    events = random_events(seed, controls)
    fast, slow, a, b = replay_both(model, text, events, 4.0)
    assert fast.state.native and fast.state.steady and fast.state._impl.native is not None
    assert a.tobytes() == b.tobytes()
    np.testing.assert_array_equal(fast.state.evaluate(DT), slow.state.evaluate(DT))


def test_the_compiled_frame_takes_a_gamepad_mapping(model):
    """The shipped gamepad mapping (two buttons, a stick in a circle) runs compiled once steady, and a button
    held, released and a stick pushed past the circle give what the generated Python gives."""
    from puppet.live.mapping import load_mapping
    from puppet.resources import mappings_dir

    m = load_mapping(mappings_dir() / "gamepad_default.toml", k=K)
    buttons = [e.controls[0] for e in m.entries if e.button is not None]
    sticks = [e.controls for e in m.entries if e.circle]
    assert buttons and sticks
    axes = [c for e in m.entries if e.button is None for c in e.controls]
    events = []
    for f in range(150):
        t = f * DT + 0.001
        events += [ControlEvent("pad", c, 0.9 * math.sin(f / 9 + i), t) for i, c in enumerate(axes)]
        if f % 40 in (5, 25):
            events += [ControlEvent("pad", b, 1.0 if f % 40 == 5 else 0.0, t, "button") for b in buttons]
    fast = Engine(model, m, native=True)
    slow = Engine(model, m, native=False)
    a = fast.replay(events, t0=0.0, seconds=2.5)
    b = slow.replay(events, t0=0.0, seconds=2.5)
    assert fast.state.native and fast.state._impl.native is not None
    assert a.tobytes() == b.tobytes() and np.abs(np.diff(a, axis=0)).max() > 0


def test_an_engine_that_ran_compiled_is_collected(model):
    """The compiled frame holds the Python frame's callbacks, a cycle: the collector must see through it."""
    import gc
    import weakref

    eng = Engine(model, parse_mapping(fader_box(8)))
    frame = [ControlEvent("box", f"c{i}", 0.5, 0.0) for i in range(8)]
    for f in range(3):
        eng.step(frame, (f + 1) * DT)
    assert eng.state._impl.native is not None
    gone = weakref.ref(eng.state)
    del eng
    gc.collect()
    assert gone() is None


class OddEvent:
    """An event of another class whose attributes are properties (Python code runs on each read)."""

    def __init__(self, ev: ControlEvent) -> None:
        self._ev = ev

    device = property(lambda self: self._ev.device)
    control = property(lambda self: self._ev.control)
    value = property(lambda self: self._ev.value)
    t = property(lambda self: self._ev.t)
    kind = property(lambda self: self._ev.kind)


def test_events_of_any_class_take_the_same_way_in(model):
    """ControlEvents mixed with events of another class (their attributes read by getattr, the list copied
    first), NaN among them: the same take as the generated Python."""
    events = events_for(5, 8, 120)
    mixed = [OddEvent(ev) if i % 3 == 0 else ev for i, ev in enumerate(events)]
    fast, slow, a, b = replay_both(model, fader_box(8), mixed, 2.0)
    assert fast.state._impl.native is not None
    assert a.tobytes() == b.tobytes()
    plain = Engine(model, parse_mapping(fader_box(8)), native=False).replay(events, t0=0.0, seconds=2.0)
    assert a.tobytes() == plain.tobytes()
