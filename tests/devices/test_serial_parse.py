"""The serial line protocol parser, the calibration and its file, and the calibrator (pure: no port)."""

from __future__ import annotations

import pytest

from devices import DeviceError
from devices.serial_parse import (
    MAX_LINE,
    Calibration,
    CalibrationError,
    Calibrator,
    ControlRange,
    LineParser,
    parse_channels,
    parse_range,
)


def parser(channels=None, **kw) -> LineParser:
    """A parser that does not skip a first half line (the tests feed whole lines from the start)."""
    return LineParser(channels, skip_first=False, **kw)


# ---- lines ---------------------------------------------------------------------------------------------------
def test_numbers_are_a0_a1_a2():
    p = parser()
    assert p.feed(b"512,300,1023\n") == [(("a0", 512.0), ("a1", 300.0), ("a2", 1023.0))]
    assert p.feed(b"1 2 3\n1, 2 ,3,\n") == [(("a0", 1.0), ("a1", 2.0), ("a2", 3.0))] * 2
    assert p.lines_ok == 3 and p.lines_bad == 0 and p.bytes_dropped == 0


def test_numbers_named_by_channels():
    p = parser(parse_channels("flex1..flex5"))
    (reading,) = p.feed(b"1,2,3,4.5,-5e2\n")
    assert reading == (("flex1", 1.0), ("flex2", 2.0), ("flex3", 3.0), ("flex4", 4.5), ("flex5", -500.0))


def test_name_value_pairs():
    p = parser()
    assert p.feed(b"thumb=512 index=300\n") == [(("thumb", 512.0), ("index", 300.0))]
    assert p.feed(b"thumb=1,index = 2\n") == [(("thumb", 1.0), ("index", 2.0))]
    assert p.feed(b"thumb:3 index:4\n") == [(("thumb", 3.0), ("index", 4.0))]  # the Arduino plotter's form
    assert p.lines_ok == 3


def test_pairs_with_channels_ignore_unknown_names():
    p = parser(["thumb", "index"])
    assert p.feed(b"thumb=1 ms=1234 index=2\n") == [(("thumb", 1.0), ("index", 2.0))]
    assert p.fields_ignored == 1 and p.lines_bad == 0


def test_crlf_empty_lines_and_comments():
    p = parser()
    assert p.feed(b"1,2\r\n\r\n\n# sketch v2\r\n3,4\r\n") == [
        (("a0", 1.0), ("a1", 2.0)),
        (("a0", 3.0), ("a1", 4.0)),
    ]
    assert p.lines_bad == 0


def test_chunks_split_anywhere():
    data = b"10,20,30\r\n40,50,60\n70,80,90\n"
    whole = parser().feed(data)
    for size in (1, 2, 3, 7):
        p = parser()
        got = []
        for i in range(0, len(data), size):
            got += p.feed(data[i : i + size])
        assert got == whole


def test_half_line_at_start_is_skipped():
    p = LineParser()
    assert p.feed(b"3,1023\n5") == []
    assert p.bytes_dropped == len(b"3,1023\n") and p.lines_bad == 0
    assert p.feed(b"12,300,7\n") == [(("a0", 512.0), ("a1", 300.0), ("a2", 7.0))]


def test_skip_first_waits_for_a_newline_across_chunks():
    p = LineParser()
    assert p.feed(b"0,1") == [] and p.feed(b"1,2") == []
    assert p.feed(b"\n1,2\n") == [(("a0", 1.0), ("a1", 2.0))]
    assert p.bytes_dropped == 7


def test_reset_skips_again_and_drops_the_partial_line():
    p = parser()
    assert p.feed(b"1,2\n3,") == [(("a0", 1.0), ("a1", 2.0))]
    p.reset()
    assert p.feed(b"4\n5,6\n") == [(("a0", 5.0), ("a1", 6.0))]


def test_garbage_mid_stream_resynchronises():
    p = parser()
    data = b"1,2,3\n\xff\xfe\x00garbage\n4,x,6\nhello world\n7,8,9\n"
    assert p.feed(data) == [(("a0", 1.0), ("a1", 2.0), ("a2", 3.0)), (("a0", 7.0), ("a1", 8.0), ("a2", 9.0))]
    assert p.lines_ok == 2 and p.lines_bad == 3
    assert p.bytes_dropped == len(b"\xff\xfe\x00garbage\n4,x,6\nhello world\n")
    assert "hello world" in p.last_bad and "not a number" in p.last_bad
    assert "3 bad" in p.stats.summary()


def test_binary_noise_never_raises():
    import random

    rng = random.Random(1)
    p = LineParser(["a", "b"])
    for _ in range(200):
        p.feed(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 64))))
    assert p.feed(b"\n1,2\n")[-1] == (("a", 1.0), ("b", 2.0))


def test_non_finite_numbers_are_bad():
    p = parser()
    assert p.feed(b"1,2\nnan,1\n1,inf\nx=nan\n3,4\n") == [(("a0", 1.0), ("a1", 2.0)), (("a0", 3.0), ("a1", 4.0))]
    assert p.lines_bad == 3


def test_wrong_field_count_with_channels():
    p = parser(["a", "b", "c"])
    assert p.feed(b"1,2\n1,2,3,4\n1,2,3\n") == [(("a", 1.0), ("b", 2.0), ("c", 3.0))]
    assert p.lines_bad == 2 and "expected 3 fields (a, b, c), got 4" in p.last_bad


def test_wrong_field_count_learned_then_relearned():
    p = parser()
    assert len(p.feed(b"1,2,3\n")) == 1
    # two lines merged by a lost newline have the wrong count
    assert p.feed(b"1,2,31,2,3\n") == []
    assert p.lines_bad == 1 and "expected 3 fields, got 5" in p.last_bad
    assert len(p.feed(b"4,5,6\n")) == 1
    # a reflashed sketch that now sends 2 values is adopted after a few consistent lines
    out = p.feed(b"1,2\n1,2\n1,2\n1,2\n")
    assert out == [(("a0", 1.0), ("a1", 2.0))] * 2
    assert p.lines_bad == 3


def test_mixed_or_malformed_pairs_are_bad():
    p = parser()
    assert p.feed(b"512 thumb=3\nthumb=\n=3\n9x=1\nthumb=1\n") == [(("thumb", 1.0),)]
    assert p.lines_bad == 4


def test_overlong_line_without_newline_is_dropped_until_the_next():
    p = parser(max_line=64)
    assert p.feed(b"1,2\n" + b"9" * 50) == [(("a0", 1.0), ("a1", 2.0))]
    assert p.feed(b"9" * 50) == []  # now over the cap: dropped
    assert p.lines_bad == 1 and "overlong" in p.last_bad
    assert p.feed(b"9" * 500) == []  # still no newline: still dropping
    assert p.feed(b"99,99\n3,4\n") == [(("a0", 3.0), ("a1", 4.0))]
    assert p.lines_bad == 1
    assert p.bytes_dropped == 100 + 500 + len(b"99,99\n")


def test_overlong_complete_line_is_bad():
    p = parser()
    assert p.feed(b"1," * MAX_LINE + b"1\n5\n") == [(("a0", 5.0),)]
    assert p.lines_bad == 1 and "overlong" in p.last_bad


def test_parser_is_fast():
    import time

    line = b"512,300,1023,17,900\r\n"
    data = line * 20000
    p = LineParser(parse_channels("flex1..flex5"), skip_first=False)
    t0 = time.perf_counter()
    n = sum(len(p.feed(data[i : i + 4096])) for i in range(0, len(data), 4096))
    elapsed = time.perf_counter() - t0
    assert n == 20000 and p.lines_bad == 0
    assert elapsed < 1.0  # about 886 lines/s at 115200 baud; this is far more


# ---- the spec's little grammars ------------------------------------------------------------------------------
def test_parse_channels():
    assert parse_channels("flex1..flex3,thumb") == ["flex1", "flex2", "flex3", "thumb"]
    assert parse_channels("s0..3") == ["s0", "s1", "s2", "s3"]
    assert parse_channels(" a , b ") == ["a", "b"]
    for bad in ("a,,b", "a,a", "1x", "f3..f1", "a b"):
        with pytest.raises(ValueError):
            parse_channels(bad)


def test_parse_range():
    assert parse_range("0:1023") == (0.0, 1023.0)
    assert parse_range("-512:511") == (-512.0, 511.0)
    assert parse_range("0..4095") == (0.0, 4095.0)
    for bad in ("1023:0", "5", "a:b", "0:inf"):
        with pytest.raises(ValueError):
            parse_range(bad)


# ---- calibration ---------------------------------------------------------------------------------------------
def test_control_range_maps_clips_and_inverts():
    r = ControlRange(200.0, 800.0)
    assert r.normalise(200) == 0.0 and r.normalise(800) == 1.0 and r.normalise(500) == pytest.approx(0.5)
    assert r.normalise(0) == 0.0 and r.normalise(1023) == 1.0
    inv = ControlRange(200.0, 800.0, invert=True)
    assert inv.normalise(200) == 1.0 and inv.normalise(800) == 0.0 and inv.normalise(350) == pytest.approx(0.75)
    assert inv.normalise(-5) == 1.0
    with pytest.raises(ValueError):
        ControlRange(5.0, 5.0)


def test_calibration_falls_back_to_the_default_range():
    cal = Calibration({"flex1": ControlRange(100.0, 300.0)})
    default = ControlRange(0.0, 1023.0)
    assert cal.normalise("flex1", 200, default) == pytest.approx(0.5)
    assert cal.normalise("flex2", 1023, default) == 1.0
    assert cal.normalise("flex2", 7.5) == 7.5


def test_calibration_toml_round_trip(tmp_path):
    cal = Calibration(
        {
            "flex1": ControlRange(212.0, 801.5),
            "flex2": ControlRange(-3.25, 1e20, invert=True),
            "imu.x": ControlRange(0.0, 1.0),
            'we"ird\\name': ControlRange(1.0, 2.0),
        },
        device='serial:///dev/ttyACM0?baud=115200&channels="x"',
    )
    path = tmp_path / "glove.toml"
    cal.save(path)
    text = path.read_text()
    assert text.startswith("# facepuppet") and "version = 1" in text and "[controls.flex1]" in text
    back = Calibration.load(path)
    assert back == cal and list(back.controls) == list(cal.controls)
    import tomllib

    assert tomllib.loads(text)["controls"]["flex2"] == {"raw_min": -3.25, "raw_max": 1e20, "invert": True}


def test_calibration_accepts_integers_and_default_invert():
    cal = Calibration.from_toml("version = 1\n[controls.a]\nraw_min = 0\nraw_max = 10\n")
    assert cal.controls == {"a": ControlRange(0.0, 10.0, False)}


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("version = 1\n[controls.flex1]\nraw_min = 1\nraw_max = 'x'\n", "glove.toml: controls.flex1.raw_max:"),
        ("version = 1\n[controls.flex1]\nraw_max = 5\n", "glove.toml: controls.flex1.raw_min: missing"),
        ("version = 1\n[controls.flex1]\nraw_min = 5\nraw_max = 1\n", "controls.flex1.raw_max: must be above"),
        ("version = 1\n[controls.f]\nraw_min = 0\nraw_max = 1\ninvert = 1\n", "controls.f.invert: expected true"),
        ("version = 1\n[controls.f]\nraw_min = 0\nrawmax = 1\n", "glove.toml: controls.f.rawmax: unknown key"),
        ("version = 1\n[controls.f]\nraw_min = true\nraw_max = 1\n", "controls.f.raw_min: expected a finite"),
        ("version = 1\n[controls.f]\nraw_min = nan\nraw_max = 1\n", "controls.f.raw_min: expected a finite"),
        ("version = 1\ncontrols = 3\n", "glove.toml: controls: expected a table"),
        ("version = 1\ncontrols = { f = 3 }\n", "glove.toml: controls.f: expected a table"),
        ("[controls.f]\nraw_min = 0\nraw_max = 1\n", "glove.toml: version: missing"),
        ("version = 2\n", "glove.toml: version: 2 is newer than this facepuppet reads (1); upgrade"),
        ("version = '1'\n", "glove.toml: version: expected a positive integer"),
        ("version = 1\nchannels = 3\n", "glove.toml: channels: unknown key"),
        ("version = 1\n[controls.f\n", "glove.toml: not valid TOML:"),
    ],
)
def test_malformed_calibration_names_the_file_and_key(tmp_path, text, expected):
    path = tmp_path / "glove.toml"
    path.write_text(text)
    with pytest.raises(CalibrationError) as info:
        Calibration.load(path)
    assert expected in str(info.value)
    assert str(info.value).startswith(str(path))


def test_missing_or_binary_calibration_file(tmp_path):
    with pytest.raises(CalibrationError, match=r"nope\.toml: no such calibration file"):
        Calibration.load(tmp_path / "nope.toml")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe")
    with pytest.raises(CalibrationError, match="not UTF-8"):
        Calibration.load(tmp_path / "bin.toml")
    assert issubclass(CalibrationError, DeviceError)


# ---- the calibrator ------------------------------------------------------------------------------------------
def test_calibrator_records_min_and_max():
    c = Calibrator()
    p = parser(["flex1", "flex2", "flex3"])
    for reading in p.feed(b"500,10,7\n200,900,7\n800,400,7\n650,1000,7\n"):
        c.add_reading(reading)
    assert c.ranges == {"flex1": (200.0, 800.0), "flex2": (10.0, 1000.0), "flex3": (7.0, 7.0)}
    assert c.samples == {"flex1": 4, "flex2": 4, "flex3": 4}
    assert c.unmoved() == ["flex3"]
    cal = c.calibration(margin=0.0, invert=["flex2"])
    assert cal.controls == {"flex1": ControlRange(200.0, 800.0), "flex2": ControlRange(10.0, 1000.0, True)}
    narrowed = c.calibration(margin=0.1)
    assert narrowed.controls["flex1"] == ControlRange(260.0, 740.0)


def test_calibrator_keeps_a_base_calibrations_inverts_and_unseen_controls():
    base = Calibration({"flex1": ControlRange(0.0, 5.0, True), "flex9": ControlRange(1.0, 2.0)}, device="old")
    c = Calibrator()
    c.add("flex1", 100)
    c.add("flex1", 300)
    cal = c.calibration(margin=0.0, base=base)
    assert cal.controls == {"flex1": ControlRange(100.0, 300.0, True), "flex9": ControlRange(1.0, 2.0)}
    assert cal.device == "old"
