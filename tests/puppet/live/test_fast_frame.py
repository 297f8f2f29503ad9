"""The engine's fast frame: the generated frame that takes its own events, the compiled clamp (the box left out
where it cannot bite) and the float32 copy, the numpy plan's raw values packed in. Each must give, bit for bit,
what the general way gives: the events fed one by one, the frame, the model's clamp as plain floats."""

import math
import re
import struct

import numpy as np
import pytest

from devices.events import ControlEvent
from puppet.face.model import FaceModel, clamp_list
from puppet.live.engine import Engine
from puppet.live.evaluator import Limits, MappingState
from puppet.live.mapping import parse_mapping
from tests.puppet.live.test_paths import DT, K, fader_box, random_events, random_mapping, with_nonfinite


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((300, K)) * np.linspace(5, 1, K) @ rng.standard_normal((K, 40))
    return FaceModel.fit(X, k=K)


def general_way(eng: Engine) -> Engine:
    """The engine with the fast way in switched off: its frames take the writer, then the compiled frame."""
    st = eng.state
    st._fast_ok = False
    st._refresh_fused()
    assert st.frame_events is None
    return eng


def no_device_filters(text: str) -> str:
    """The mapping without device filters (which keep the general way) nor pick-up (which can keep a random
    stream from ever being steady)."""
    return re.sub(r'(device = "[^"]*"|takeover = "pickup")\n', "", text)


@pytest.mark.parametrize("path", ["scalar", "hybrid"])
@pytest.mark.parametrize("seed", range(8))
def test_the_frame_that_takes_its_events_is_the_general_way_bit_for_bit(model, seed, path):
    """Random mappings (every feature but device filters and priority, which keep the general way), clean and
    with NaN and infinite values slipped in: the same frames to the bit, the same non-finite counts. A hybrid
    of such a mapping (buttons, circles...) keeps its scalar code, and the generated frame with it."""
    n = 40 if path == "hybrid" else (10 if seed % 2 else 24)
    text, controls = random_mapping(300 + seed, n, combine=["add", "max"][seed % 2])
    text = no_device_filters(text)
    events = random_events(seed, controls)
    dirty, count = with_nonfinite(events, seed)
    m = parse_mapping(text, "random.toml", K)
    for evs in (events, dirty):
        fast = Engine(model, m, path=path)
        slow = general_way(Engine(model, m, path=path))
        a = fast.replay(evs, t0=0.0, seconds=4.0)
        b = slow.replay(evs, t0=0.0, seconds=4.0)
        assert a.tobytes() == b.tobytes()
        assert fast.stats.nonfinite == slow.stats.nonfinite
        assert fast.stats.nonfinite_coefficients == slow.stats.nonfinite_coefficients
    assert sum(fast.stats.nonfinite.values()) == count
    assert getattr(fast.state.frame_events, "__name__", "") == "fstable"


@pytest.mark.parametrize("n", [1, 8, 20])
def test_a_fader_box_runs_the_generated_frame_and_matches_the_general_way(model, n):
    """Every control every frame, now and then a NaN, an infinity, a button edge, an unmapped control or a
    status event among them: the fader box's frames run the generated frame that takes its events (except
    those frames, which go the general way), and agree with the general way to the bit."""
    rng = np.random.default_rng(n)
    m = parse_mapping(fader_box(n))
    fast = Engine(model, m, path="scalar")
    slow = general_way(Engine(model, m, path="scalar"))
    took = 0
    for f in range(300):
        evs = [ControlEvent("box", f"c{i}", float(rng.uniform(-0.2, 1.2)), f * DT) for i in range(n)]
        if f % 17 == 5:
            bad = [math.nan, math.inf, -math.inf][f % 3]
            evs.append(ControlEvent("box", f"c{f % n}", bad, f * DT))
        if f % 23 == 7:
            evs.append(ControlEvent("box", "elsewhere", 0.3, f * DT))
        if f % 29 == 11:
            evs.append(ControlEvent("box", "c0", 1.0, f * DT, "button"))
        took += getattr(fast.state.frame_events, "__name__", "") == "fstable"
        a = fast.step(evs, (f + 1) * DT)
        b = slow.step(evs, (f + 1) * DT)
        assert a.tobytes() == b.tobytes()
    assert took > 250
    assert fast.stats.nonfinite == slow.stats.nonfinite == {"box": len(range(5, 300, 17))}


def steady(text: str, values: list[float]) -> tuple[MappingState, MappingState]:
    """Two scalar states of one mapping, steady on ``values``."""
    m = parse_mapping(text)
    pair = []
    for _ in range(2):
        st = MappingState(m, K, path="scalar")
        st.prepare(DT)
        st.feed_latest({("box", f"c{i}"): v for i, v in enumerate(values)})
        st.values(DT)
        assert st.steady
        pair.append(st)
    return pair[0], pair[1]


@pytest.mark.parametrize("smooth", [False, True])
def test_the_compiled_clamp_is_the_models_clamp_bit_for_bit(smooth):
    """The steady frame's clamp (box, then ball, then float32) against clamp_list on the same frame's values:
    inside and outside the box, inside and outside the ball, limits on the output range exactly (where the box
    is left out), limits changed between frames, and a NaN."""
    rng = np.random.default_rng(5 + smooth)
    text = "version = 1\n" + "".join(
        f'[[map]]\ncontrol = "c{i}"\ntarget = "pc{i + 1}"\noutput = [-3.0, 3.0]\n'
        + (f'curve = "{["linear", "expo", "s-curve"][i % 3]}"\n' if i % 2 else "")
        + ("smoothing = { min_cutoff = 1.0, beta = 0.3 }\n" if smooth else "")
        for i in range(K)
    )
    a, b = steady(text, [0.5] * K)
    lims = [
        Limits.of(np.full(K, 3.0), 100.0),  # the box cannot bite: left out
        Limits.of(np.full(K, 3.0), 2.0),  # nor here, but the ball does
        Limits.of(rng.uniform(0.5, 3.5, K), 4.0),  # both
        Limits.of(rng.uniform(0.5, 3.5, K), 50.0),  # the box alone
        Limits.of(np.full(K, 3.0 - 1e-12), 50.0),  # just inside the range: the box bites, a hair
    ]
    assert not a._impl._boxed(lims[0]) and a._impl._boxed(lims[2]) and a._impl._boxed(lims[4])
    for f in range(400):
        raw = rng.uniform(-0.3, 1.3, K)
        raw[rng.uniform(size=K) < 0.2] = float(rng.choice([0.0, 1.0]))
        for st in (a, b):
            st.feed_latest({("box", f"c{i}"): float(v) for i, v in enumerate(raw)})
        lim = lims[(f // 7) % len(lims)]
        got = a.clamped(DT, lim)
        want = np.array(clamp_list(b.values(DT), lim.values, lim.max_norm), np.float32)
        assert got.dtype == np.float32 and got.tobytes() == want.tobytes()
    # a NaN reaching the clamp (no engine lets one: values are checked on the way in) stays a NaN, in both
    a.raw[0] = b.raw[0] = math.nan
    got = a.clamped(DT, lims[3])
    want = np.array(clamp_list(b.values(DT), lims[3].values, lims[3].max_norm), np.float32)
    assert np.isnan(got[0]) and got.tobytes() == want.tobytes()


def test_the_tight_box_bound_holds_whatever_the_inputs():
    """The bound that lets the clamp leave the box out: no steady frame's value passes it, whatever the
    inputs (past their ranges, at their ends), on ranges whose far end rounds, through every curve it
    covers, an invert, a button, slow and fast filters; channels it cannot cover have none."""
    rng = np.random.default_rng(11)
    parts = ["version = 1"]
    ranges = [(-3.0, 3.0), (0.1, 0.7), (-0.7, 2.2), (0.3, -2.9), (1e-3, 3.0000000000000004), (-1.0, 1.0)]
    cutoffs = [None, "1e-6", "0.5", "3.0", "50.0"]
    n = 24
    for i in range(n):
        lo, hi = ranges[i % len(ranges)]
        e = [f'[[map]]\ncontrol = "c{i}"\ntarget = "pc{i % K + 1}"\noutput = [{lo!r}, {hi!r}]']
        e.append(f'curve = "{["linear", "expo", "s-curve"][i % 3]}"')
        if i % 4 == 1:
            e.append("invert = true")
        if i % 7 == 3:
            e.append('button = "momentary"\nattack = 0.05\nrelease = 0.1')
        cut = cutoffs[i % len(cutoffs)]
        if cut is not None:
            e.append(f"smoothing = {{ min_cutoff = {cut}, beta = {float(rng.choice([0.0, 0.4, 5.0]))!r} }}")
        parts.append("\n".join(e))
    parts.append('[[map]]\ncontrol = "dz"\ntarget = "pc1"\ndeadzone = 0.1\n')  # no bound worked out
    # nor for a filter that can step a hair past both ends: at a cutoff this low its step is the whole of it,
    # and fl(o - fl(o - x)) need not be x (o = -2.9999999999999996, x = 3: 3.0000000000000004)
    parts.append('[[map]]\ncontrol = "lazy"\ntarget = "pc2"\nsmoothing = { min_cutoff = 1e-300 }\n')
    o, x = -2.9999999999999996, 3.0
    assert o - (o - x) > 3.0
    m = parse_mapping("\n\n".join(parts) + "\n", "bounds.toml", K)
    st = MappingState(m, K, path="scalar")
    st.prepare(DT)
    tight = st._impl.tight
    assert math.isinf(tight[0]) and math.isinf(tight[1]) and all(math.isfinite(t) for t in tight[2:])
    for f in range(2000):
        latest = {}
        for i in range(n):
            if i % 7 == 3:
                st.feed("box", f"c{i}", float(f % 40 < 20), "button")
            else:
                latest[("box", f"c{i}")] = float(rng.choice([-5.0, 0.0, 1.0, 7.0, rng.uniform(-0.1, 1.1)]))
        latest[("box", "dz")] = latest[("box", "lazy")] = float(rng.uniform())
        st.feed_latest(latest)
        vals = st.values(DT)
        if st.steady:
            assert all(abs(v) <= t for v, t in zip(vals, tight, strict=True))


def test_the_float32_and_float64_packs_are_numpys_casts():
    """What the compiled frame rests on: ``struct``'s native ``f`` is the C cast ``astype(float32)`` is
    (rounding, overflow to infinity, NaN), its native ``d`` the exact copy of ``array[:] = list``."""
    rng = np.random.default_rng(2)
    x = rng.standard_normal(20000) * 10.0 ** rng.integers(-46, 40, 20000)
    x = np.concatenate([x, [1e300, -1e300, math.inf, -math.inf, math.nan, -0.0, 0.0, 3.4028235677973366e38]])
    buf = np.zeros(len(x), np.float32)
    struct.Struct(f"{len(x)}f").pack_into(memoryview(buf), 0, *x.tolist())
    with np.errstate(all="ignore"):
        assert buf.tobytes() == x.astype(np.float32).tobytes()
    raw = x.tolist() + [1, True]
    d = np.zeros(len(raw))
    struct.Struct(f"{len(raw)}d").pack_into(d, 0, *raw)
    ref = np.zeros(len(raw))
    ref[:] = raw
    assert d.tobytes() == ref.tobytes()


@pytest.mark.parametrize("path", ["numpy", "hybrid"])
def test_the_numpy_plan_packs_the_raw_values_as_they_are(model, path):
    """The numpy plan's raw values go in by ``struct``: its frames are those of a state fed value by value."""
    m = parse_mapping(fader_box(40))
    eng = Engine(model, m, path=path)
    st = eng.state
    rng = np.random.default_rng(4)
    for f in range(50):
        on_numpy = path == "numpy" or st._impl.on_numpy  # the hybrid's scalar start-up frames do not use it
        eng.step([ControlEvent("box", f"c{i}", float(rng.uniform(-0.2, 1.2)), f * DT) for i in range(40)], f * DT)
        if on_numpy:
            plan = st._impl if path == "numpy" else st._impl.numpy
            assert plan.RVb.tobytes() == np.array(st.raw).tobytes()
    assert path == "numpy" or st._impl.on_numpy


def test_a_list_of_events_is_kept_as_it_is_and_other_iterables_are_copied(model):
    eng = Engine(model, parse_mapping(fader_box(4)))
    evs = [ControlEvent("box", "c0", 0.2, 0.001), ControlEvent("box", "c1", 0.4, 0.002)]
    eng.step(evs, DT, now=DT + 0.01)
    assert eng.stats.chunks[-1][1] is evs
    eng.step(iter([ControlEvent("box", "c2", 0.6, DT + 0.001)]), 2 * DT, now=2 * DT + 0.01)
    assert type(eng.stats.chunks[-1][1]) is tuple and len(eng.stats.chunks[-1][1]) == 1
    np.testing.assert_allclose(eng.stats.latencies, [DT + 0.009, DT + 0.008, DT + 0.009])
    assert eng.stats.events == 3 and eng.stats.frames == 2
