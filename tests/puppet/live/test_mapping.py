"""Mapping files: every validation error names file, key, line and a fix; every transform behaves as documented."""

from pathlib import Path

import numpy as np
import pytest

from puppet.live.evaluator import MappingState
from puppet.live.mapping import MappingError, load_mapping, parse_mapping

MAPPINGS = Path(__file__).resolve().parents[3] / "mappings"
DT = 1 / 60


def one(entry: str, extra: str = "", k: int = 6):
    text = f"version = 1\n{extra}\n[[map]]\n{entry}\n"
    return parse_mapping(text, "test.toml", k)


def run(mapping, events, frames=1, k=6):
    st = MappingState(mapping, k)
    for ev in events:
        st.feed(*ev)
    out = None
    for _ in range(frames):
        out = st.evaluate(DT)
    return out, st


BAD = [
    ("", "version", "", "add `version = 1`"),
    ('version = "1"\n[[map]]\ncontrol="a"\ntarget="pc1"', "version", "must be an integer", ""),
    ('version = 9\n[[map]]\ncontrol="a"\ntarget="pc1"', "version", "newer", "upgrade"),
    ('version = 1\ncolour = 1\n[[map]]\ncontrol="a"\ntarget="pc1"', "colour", "unknown top-level", ""),
    ('version = 1\ncombine = "mean"\n[[map]]\ncontrol="a"\ntarget="pc1"', "combine", "unknown", "add, max"),
    ('version = 1\nposes = 3\n[[map]]\ncontrol="a"\ntarget="pc1"', "poses", "table", ""),
    (
        'version = 1\n[poses]\nsmile = { jaw = 1 }\n[[map]]\ncontrol="a"\ntarget="pc1"',
        "poses.smile.jaw",
        "not a component",
        "",
    ),
    (
        'version = 1\n[poses]\nsmile = { pc9 = 1 }\n[[map]]\ncontrol="a"\ntarget="pc1"',
        "poses.smile.pc9",
        "only 6",
        "",
    ),
    (
        'version = 1\n[poses]\nsmile = { pc1 = "x" }\n[[map]]\ncontrol="a"\ntarget="pc1"',
        "poses.smile.pc1",
        "number",
        "",
    ),
    ("version = 1", "map", "no entries", ""),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\ngain = 2', "map[0].gain", "unknown key", ""),
    ('version = 1\n[[map]]\ncontrol="a"\ncontrols=["a","b"]\ntarget="pc1"', "map[0].controls", "both", ""),
    ('version = 1\n[[map]]\ntarget="pc1"', "map[0].control", "missing", "monitor"),
    ('version = 1\n[[map]]\ncontrols=["a"]\ntargets=["pc1"]', "map[0].controls", "two control names", ""),
    ('version = 1\n[[map]]\ncontrol="a"', "map[0].target", "missing", ""),
    ('version = 1\n[[map]]\ncontrols=["a","b"]\ntargets=["pc1"]', "map[0].targets", "2 control(s)", ""),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc7"', "map[0].target", "only 6 components", ""),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pose:frown"', "map[0].target", "unknown pose", "[poses]"),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="jaw"', "map[0].target", "unknown target", ""),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\ndevice=3', "map[0].device", "device name", ""),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\ninput=[0]', "map[0].input", "two numbers", ""),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\ninput=[1, 1]', "map[0].input", "empty", ""),
    # a span that overflows: every frame would be NaN
    (
        'version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\noutput=[-1e308, 1e308]',
        "map[0].output",
        "usable",
        "+-1e+06",
    ),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\ninput=[0, 1e300]', "map[0].input", "usable", "[0.0, 1.0]"),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\ncurve="log"', "map[0].curve", "unknown curve", ""),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\ncurve="expo"\nexpo=-1', "map[0].expo", "positive", ""),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\ncurve="points"', "map[0].points", "two [x, y]", ""),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\npoints=[[0.5,0],[0.2,1]]', "map[0].points", "rise", ""),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\ninvert="yes"', "map[0].invert", "true or false", ""),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\ndeadzone=1.5', "map[0].deadzone", "fraction", ""),
    (
        'version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\nsmoothing={cutoff=1}',
        "map[0].smoothing",
        "min_cutoff",
        "",
    ),
    (
        'version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\nsmoothing={min_cutoff=0}',
        "map[0].smoothing.min_cutoff",
        "positive",
        "",
    ),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\ntakeover="soft"', "map[0].takeover", "unknown", "pickup"),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\nbutton="hold"', "map[0].button", "unknown", "toggle"),
    (
        'version = 1\n[[map]]\ncontrols=["a","b"]\ntargets=["pc1","pc2"]\nbutton="toggle"',
        "map[0].button",
        "one control",
        "",
    ),
    (
        'version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\nbutton="toggle"\nattack=-1',
        "map[0].attack",
        "seconds",
        "",
    ),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\nrelease=0.2', "map[0].release", "only buttons", ""),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\npriority=1.5', "map[0].priority", "integer", ""),
    ('version = 1\n[[map]]\ncontrol="a"\ntarget="pc1"\nstep=0', "map[0].step", "positive", ""),
    ('version = 1\n[[map]\ncontrol="a"', "syntax", "not valid TOML", "fix the TOML"),
]


@pytest.mark.parametrize("text, key, message, fix", BAD, ids=[b[1] + ":" + b[2][:12] for b in BAD])
def test_each_error_names_file_key_line_and_fix(text, key, message, fix):
    with pytest.raises(MappingError) as info:
        parse_mapping(text, "faders.toml", k=6)
    err = info.value
    text_of = str(err)
    assert text_of.startswith("faders.toml")
    assert f": {key}:" in text_of
    assert message in text_of
    assert fix in text_of
    assert err.fix  # every error says how to fix it
    if key not in ("map",):
        assert err.line is not None and err.line >= 1, text_of


def test_error_line_points_at_the_key():
    text = 'version = 1\n\n[[map]]\ncontrol = "a"\ntarget = "pc1"\n\n[[map]]\ncontrol = "b"\ntarget = "pc1"\ncurve = "wobbly"\n'
    with pytest.raises(MappingError) as info:
        parse_mapping(text, "x.toml", 6)
    assert info.value.line == 10
    assert "x.toml:10: map[1].curve" in str(info.value)


def test_missing_file_is_a_mapping_error(tmp_path):
    with pytest.raises(MappingError, match="no such mapping file"):
        load_mapping(tmp_path / "none.toml")


SHIPPED = sorted(p for p in MAPPINGS.glob("*.toml") if "[[map]]" in p.read_text())


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_mappings_load(path):
    m = load_mapping(path, k=6)
    assert m.entries


def test_linear_fader_and_invert():
    m = one('control = "f"\ntarget = "pc1"\noutput = [-3.0, 3.0]')
    out, _ = run(m, [("d", "f", 0.75)])
    assert out[0] == pytest.approx(1.5)
    assert np.all(out[1:] == 0)
    m = one('control = "f"\ntarget = "pc2"\noutput = [-3.0, 3.0]\ninvert = true')
    out, _ = run(m, [("d", "f", 0.75)])
    assert out[1] == pytest.approx(-1.5)


def test_unseen_controls_contribute_nothing():
    m = one('control = "f"\ntarget = "pc1"\noutput = [-3.0, 3.0]')
    out, _ = run(m, [])
    assert np.all(out == 0)


def test_bipolar_axis_deadzone_and_curves():
    base = 'control = "x"\ntarget = "pc1"\ninput = [-1.0, 1.0]\noutput = [-2.0, 2.0]\n'
    m = one(base + "deadzone = 0.2")
    assert run(m, [("d", "x", 0.1)])[0][0] == 0.0
    assert run(m, [("d", "x", -0.6)])[0][0] == pytest.approx(-2.0 * 0.5)
    assert run(m, [("d", "x", 1.0)])[0][0] == pytest.approx(2.0)
    m = one(base + 'curve = "expo"\nexpo = 2.0')
    assert run(m, [("d", "x", -0.5)])[0][0] == pytest.approx(-0.5)
    m = one(base + 'curve = "s-curve"')
    assert run(m, [("d", "x", 0.5)])[0][0] == pytest.approx(2.0 * 0.25 / (0.25 + 0.25))
    m = one(base + "points = [[0, 0], [0.5, 0.1], [1, 1]]")
    assert run(m, [("d", "x", 0.75)])[0][0] == pytest.approx(2.0 * 0.55)


def test_two_d_control_on_two_components_limited_to_a_circle():
    m = one(
        'controls = ["x", "y"]\ntargets = ["pc2", "pc1"]\ninput = [-1.0, 1.0]\noutput = [-3.0, 3.0]\ncircle = true'
    )
    out, _ = run(m, [("d", "x", 1.0), ("d", "y", 1.0)])
    assert out[1] == pytest.approx(3.0 / np.sqrt(2))
    assert out[0] == pytest.approx(3.0 / np.sqrt(2))
    out, _ = run(m, [("d", "x", 0.5), ("d", "y", 0.0)])
    assert out[1] == pytest.approx(1.5) and out[0] == pytest.approx(0.0)


def test_relative_encoder_accumulates_steps():
    m = one('control = "enc"\ntarget = "pc1"\noutput = [-3.0, 3.0]\nstep = 0.05')
    st = MappingState(m, 6)
    for _ in range(4):
        st.feed("d", "enc", 1.0, "relative")
    # starts at the middle of the input range, 4 steps of 5% up
    assert st.evaluate(DT)[0] == pytest.approx(6.0 * 0.7 - 3.0)
    st.feed("d", "enc", -100.0, "relative")
    assert st.evaluate(DT)[0] == pytest.approx(-3.0)


def test_momentary_button_with_attack_and_release():
    m = one(
        'control = "b"\ntarget = "pc4"\noutput = [0.0, 2.0]\nbutton = "momentary"\nattack = 0.1\nrelease = 0.2'
    )
    st = MappingState(m, 6)
    st.feed("d", "b", 1.0, "button")
    levels = [st.evaluate(DT)[3] for _ in range(8)]
    assert levels[0] == pytest.approx(2.0 * (DT / 0.1))
    assert levels[-1] == pytest.approx(2.0)
    st.feed("d", "b", 0.0, "button")
    down = [st.evaluate(DT)[3] for _ in range(15)]
    assert down[0] == pytest.approx(2.0 - 2.0 * DT / 0.2)
    assert down[-1] == 0.0


def test_toggle_button_flips_on_each_press():
    m = one('control = "b"\ntarget = "pc1"\noutput = [0.0, 1.0]\nbutton = "toggle"')
    st = MappingState(m, 6)
    st.feed("d", "b", 1.0, "button")
    st.feed("d", "b", 0.0, "button")
    assert st.evaluate(DT)[0] == 1.0
    st.feed("d", "b", 1.0, "button")
    assert st.evaluate(DT)[0] == 0.0


def test_one_euro_smoothing_reduces_jitter_and_follows_a_step():
    m = one('control = "f"\ntarget = "pc1"\noutput = [0.0, 1.0]\nsmoothing = { min_cutoff = 1.0, beta = 0.0 }')
    st = MappingState(m, 6)
    rng = np.random.default_rng(0)
    raw, smooth = [], []
    for _ in range(600):
        v = 0.5 + 0.02 * rng.standard_normal()
        raw.append(v)
        st.feed("d", "f", v)
        smooth.append(st.evaluate(DT)[0])
    assert np.std(smooth[60:]) < 0.3 * np.std(raw[60:])
    for _ in range(300):
        st.feed("d", "f", 1.0)
        last = st.evaluate(DT)[0]
    assert last == pytest.approx(1.0, abs=1e-3)
    # beta raises the cutoff with speed: a fast move lags less
    fast = one('control = "f"\ntarget = "pc1"\noutput = [0.0, 1.0]\nsmoothing = { min_cutoff = 1.0, beta = 5.0 }')
    a, b = MappingState(m, 6), MappingState(fast, 6)
    for s in (a, b):
        s.feed("d", "f", 0.0)
        s.evaluate(DT)
        s.feed("d", "f", 1.0)
    assert b.evaluate(DT)[0] > a.evaluate(DT)[0]


def test_soft_takeover_waits_for_the_fader_to_cross():
    m = one('control = "f"\ntarget = "pc1"\noutput = [-3.0, 3.0]\ntakeover = "pickup"')
    st = MappingState(m, 6)
    st.reset(current=np.array([1.5, 0, 0, 0, 0, 0]))
    st.feed("d", "f", 0.1)  # fader far below the current value
    assert st.evaluate(DT)[0] == pytest.approx(1.5)
    st.feed("d", "f", 0.5)
    assert st.evaluate(DT)[0] == pytest.approx(1.5)
    st.feed("d", "f", 0.8)  # crosses 0.75, where the face is: picked up
    assert st.evaluate(DT)[0] == pytest.approx(1.8)
    st.feed("d", "f", 0.2)
    assert st.evaluate(DT)[0] == pytest.approx(-1.8)


def test_combine_add_max_and_priority():
    two = 'control = "a"\ntarget = "pc1"\noutput = [0.0, 1.0]\n{extra}\n[[map]]\ncontrol = "b"\ntarget = "pc1"\noutput = [0.0, 2.0]\n{extra2}'
    ev = [("d", "a", 1.0), ("d", "b", 0.25)]
    assert run(one(two.format(extra="", extra2="")), ev)[0][0] == pytest.approx(1.5)
    assert run(one(two.format(extra="", extra2=""), 'combine = "max"'), ev)[0][0] == pytest.approx(1.0)
    pri = one(two.format(extra="priority = 2", extra2="priority = 1"), 'combine = "priority"')
    assert run(pri, ev)[0][0] == pytest.approx(1.0)
    pri = one(two.format(extra="priority = 1", extra2="priority = 2"), 'combine = "priority"')
    assert run(pri, ev)[0][0] == pytest.approx(0.5)


def test_pose_target_adds_its_vector():
    m = one('control = "p"\ntarget = "pose:smile"', "[poses]\nsmile = { pc3 = -1.5, pc5 = 0.5 }")
    out, _ = run(m, [("d", "p", 0.5)])
    np.testing.assert_allclose(out, [0, 0, -0.75, 0, 0.25, 0])
    np.testing.assert_array_equal(m.driven_components(6), [False, False, True, False, True, False])


def test_device_filter():
    m = one('control = "cc1"\ndevice = "nano"\ntarget = "pc1"\noutput = [0.0, 1.0]')
    assert run(m, [("other", "cc1", 1.0)])[0][0] == 0.0
    assert run(m, [("nanoKONTROL2 MIDI 1", "cc1", 1.0)])[0][0] == 1.0


def test_no_text_of_a_mapping_reaches_the_code_it_compiles_to():
    # a mapping is data: its names go to lookups, never into the generated frame code (not even a comment)
    text = (
        "version = 1\n[poses]\nevil = { pc1 = 1.0 }\n"
        '[[map]]\ncontrol = "a\\"); __import__(\'os\').system(\'echo PWNED\') #"\ntarget = "pc1"\n'
        "smoothing = { min_cutoff = 1.0 }\n"
        '[[map]]\ncontrol = "PWNED2"\ndevice = "PWNED3"\ntarget = "pose:evil"\nbutton = "toggle"\n'
    )
    m = parse_mapping(text, "evil.toml", k=3)
    for path in ("scalar", "numpy", "hybrid"):
        st = MappingState(m, 3, path=path)
        st.feed("dev", "a\"); __import__('os').system('echo PWNED') #", 0.5)
        st.evaluate(1 / 60)
        assert "PWNED" not in st.source() and "evil" not in st.source(), path
