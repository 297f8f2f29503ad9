"""The MIDI byte parser and the controller profiles, from real MIDI bytes and profile files (no MIDI library)."""

from __future__ import annotations

import sys
import textwrap

import pytest

from devices.midi_parse import MidiParser, Parsed, decode_relative, pitchbend_value
from devices.midi_profiles import (
    PROFILE_DIR,
    ProfileError,
    find_profile,
    load_profile,
    load_profiles,
    parse_profile,
    profile_ids,
)


def make_profile(tmp_path, body: str, name: str = "test"):
    path = tmp_path / f"{name}.toml"
    path.write_text(textwrap.dedent(body))
    return load_profile(path)


def feed_all(parser: MidiParser, *messages: list[int]) -> list[Parsed]:
    out: list[Parsed] = []
    for m in messages:
        out.extend(parser.feed(m))
    return out


def cc(n: int, v: int, ch: int = 1) -> list[int]:
    return [0xB0 | (ch - 1), n, v]


def nrpn(param: int, value: int, order: str = "msb-first", select: str = "msb-first", ch: int = 1) -> list[list]:
    pm, pl = divmod(param, 128)
    vm, vl = divmod(value, 128)
    sel = [cc(99, pm, ch), cc(98, pl, ch)] if select == "msb-first" else [cc(98, pl, ch), cc(99, pm, ch)]
    data = [cc(6, vm, ch), cc(38, vl, ch)] if order == "msb-first" else [cc(38, vl, ch), cc(6, vm, ch)]
    return sel + data


# ---- the pure modules import no MIDI library -------------------------------------------------------------
def test_parser_and_profiles_import_no_midi_library():
    import subprocess

    code = "import sys, devices.midi_parse, devices.midi_profiles; print('mido' in sys.modules, 'rtmidi' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


# ---- one parser, the messages in, the events out ------------------------------------------------------
PADS = """
name = "pads"
match = ["Pads"]
channel = 10
[controls]
pad1 = { note = 36 }
pad2 = { note = 37, channel = 1 }
bend = { pitchbend = true, unipolar = true }
squeeze = { pressure = true }
pad1_at = { aftertouch = 36 }
"""
HEAD = 'name = "Box"\nmatch = ["Box"]\n'


def case(id: str, messages: list[list[int]], expected: list[Parsed], *, profile: str | None = None, **options):
    """Fed one by one to a fresh ``MidiParser(profile, **options)``, ``messages`` give ``expected``.

    ``profile`` is a shipped profile's id or the text of a profile file.
    """
    return pytest.param(profile, options, messages, expected, id=id)


PARSES = [
    # 7-bit control change
    case("cc-full", [[0xB0, 7, 127]], [Parsed("cc7", 1.0, "continuous")]),
    case("cc-zero", [[0xB0, 7, 0]], [Parsed("cc7", 0.0, "continuous")]),
    case("cc-middle", [[0xB0, 74, 64]], [Parsed("cc74", 64 / 127, "continuous")]),
    case(
        "cc-has-the-same-name-on-any-channel-without-a-filter",
        [cc(7, 10, ch=1), cc(7, 20, ch=16)],
        [Parsed("cc7", 10 / 127, "continuous"), Parsed("cc7", 20 / 127, "continuous")],
    ),
    case(
        "channel-filter-drops-other-channels",
        [cc(7, 10, ch=1), cc(7, 20, ch=2), [0x90, 36, 100], [0x91, 36, 100], [0xE0, 0, 64]],
        [Parsed("cc7", 20 / 127, "continuous"), Parsed("note36", 100 / 127, "button")],
        channel=2,
    ),
    # the byte stream
    case("realtime-bytes-inside-a-message-are-skipped", [[0xB0, 0xF8, 7, 0xFE, 5]], [Parsed("cc7", 5 / 127, "continuous")]),
    case("realtime-clock-alone", [[0xF8]], []),
    case("realtime-start-and-stop", [[0xFA, 0xFC]], []),
    case("stray-data", [[5, 6, 7]], []),
    case("program-change", [[0xC0, 5]], []),
    case("program-change-in-running-status", [[0xC0, 5, 6]], []),
    # notes, pitch bend, pressure
    case("note-on-is-a-button-with-its-velocity", [[0x90, 36, 127]], [Parsed("note36", 1.0, "button")]),
    case("note-on-velocity-zero-is-off", [[0x90, 36, 0]], [Parsed("note36", 0.0, "button")]),
    case("note-on-soft", [[0x90, 40, 64]], [Parsed("note40", 64 / 127, "button")]),
    case("note-off-ignores-its-velocity", [[0x80, 40, 64]], [Parsed("note40", 0.0, "button")]),
    case("pitchbend-bottom-is-minus-one", [[0xE0, 0, 0]], [Parsed("pitchbend", -1.0, "continuous")]),
    case("pitchbend-centre-is-zero", [[0xE0, 0, 64]], [Parsed("pitchbend", 0.0, "continuous")]),
    case("pitchbend-top-is-one", [[0xE0, 127, 127]], [Parsed("pitchbend", 1.0, "continuous")]),
    case("pitchbend-three-quarters-is-a-half", [[0xE0, 0, 96]], [Parsed("pitchbend", pytest.approx(0.5, abs=1e-3), "continuous")]),
    case("channel-pressure-full", [[0xD0, 127]], [Parsed("pressure", 1.0, "continuous")]),
    case("channel-pressure-on-channel-4", [[0xD3, 0]], [Parsed("pressure", 0.0, "continuous")]),
    case("poly-aftertouch", [[0xA0, 36, 64]], [Parsed("aftertouch36", 64 / 127, "continuous")]),
    # 14-bit CC and NRPN need a declaration or the NRPN select CCs
    case(
        "msb-and-lsb-ccs-without-a-14bit-declaration-are-separate-7bit-controls",
        [cc(1, 64), cc(33, 1)],
        [Parsed("cc1", 64 / 127, "continuous"), Parsed("cc33", 1 / 127, "continuous")],
    ),
    case(
        "nrpn-off-reads-the-select-and-data-ccs-as-plain-controls",
        nrpn(300, 1),  # parameter 300 = 2 * 128 + 44, value 1 = 0 * 128 + 1
        [Parsed("cc99", 2 / 127, "continuous"), Parsed("cc98", 44 / 127, "continuous"),
         Parsed("cc6", 0.0, "continuous"), Parsed("cc38", 1 / 127, "continuous")],
        nrpn=False,
    ),
    case(
        "nrpn-off-in-the-profile-lets-it-name-cc99",
        [cc(99, 127)],
        [Parsed("sel", 1.0, "continuous")],
        profile='name = "x"\nmatch = []\nnrpn = false\n[controls]\nsel = { cc = 99 }\n',
    ),
    # a shipped profile names the factory controls
    case(
        "nanokontrol2-fader-knob-and-cc32-a-solo-button-not-the-lsb-of-fader1",
        [cc(0, 127), cc(16, 0), cc(32, 127), cc(32, 0)],
        [Parsed("fader1", 1.0, "continuous"), Parsed("knob1", 0.0, "continuous"),
         Parsed("solo1", 1.0, "button"), Parsed("solo1", 0.0, "button")],
        profile="nanokontrol2",
    ),
    case(
        "nanokontrol2-mute-rec-and-transport-buttons",
        [cc(48, 127), cc(71, 127), cc(41, 127)],
        [Parsed("mute1", 1.0, "button"), Parsed("rec8", 1.0, "button"), Parsed("play", 1.0, "button")],
        profile="nanokontrol2",
    ),
    case("nanokontrol2-rpn-select-is-consumed", [cc(100, 5)], [], profile="nanokontrol2"),
    case("nanokontrol2-cc-not-in-the-profile-keeps-its-raw-name", [cc(90, 5)], [Parsed("cc90", 5 / 127, "continuous")], profile="nanokontrol2"),
    # a profile's channels, notes, pitch bend and pressure
    case("pads-note-on-the-profile-channel", [[0x99, 36, 127]], [Parsed("pad1", 1.0, "button")], profile=PADS),
    case("pads-note-off-on-the-profile-channel", [[0x89, 36, 0]], [Parsed("pad1", 0.0, "button")], profile=PADS),
    case("pads-another-channel-is-not-the-controls", [[0x90, 36, 127]], [Parsed("note36", 1.0, "button")], profile=PADS),
    case("pads-a-control-with-its-own-channel", [[0x90, 37, 127]], [Parsed("pad2", 1.0, "button")], profile=PADS),
    case("pads-unipolar-pitchbend-top", [[0xE9, 127, 127]], [Parsed("bend", 1.0, "continuous")], profile=PADS),
    case("pads-unipolar-pitchbend-bottom", [[0xE9, 0, 0]], [Parsed("bend", 0.0, "continuous")], profile=PADS),
    case("pads-channel-pressure", [[0xD9, 127]], [Parsed("squeeze", 1.0, "continuous")], profile=PADS),
    case("pads-poly-aftertouch", [[0xA9, 36, 127]], [Parsed("pad1_at", 1.0, "continuous")], profile=PADS),
    case(
        "the-same-cc-on-different-channels-is-two-controls",
        [cc(7, 0, ch=1), cc(7, 0, ch=2), cc(7, 0, ch=3)],
        [Parsed("a", 0.0, "continuous"), Parsed("b", 0.0, "continuous"), Parsed("cc7", 0.0, "continuous")],
        profile=HEAD + "[controls]\na = { cc = 7, channel = 1 }\nb = { cc = 7, channel = 2 }\n",
    ),
]  # fmt: skip


@pytest.mark.parametrize(("profile", "options", "messages", "expected"), PARSES)
def test_messages_parse_to_named_events(tmp_path, profile, options, messages, expected):
    if profile is not None:
        profile = make_profile(tmp_path, profile) if "\n" in profile else load_profile(profile)
    assert feed_all(MidiParser(profile, **options), *messages) == expected


def test_pitchbend_value_of_a_14bit_number():
    assert pitchbend_value(0) == -1.0 and pitchbend_value(8192) == 0.0 and pitchbend_value(16383) == 1.0
    assert pitchbend_value(4096) == -0.5


def test_channel_filter_rejects_a_bad_channel():
    with pytest.raises(ValueError):
        MidiParser(channel=17)


# ---- the byte stream, message after message ----------------------------------------------------------------
def test_running_status_in_one_buffer_and_across_calls():
    p = MidiParser()
    assert [e.value for e in p.feed([0xB0, 7, 1, 7, 2, 7])] == [1 / 127, 2 / 127]
    assert p.feed([3]) == [Parsed("cc7", 3 / 127, "continuous")]  # the rest of the third message
    assert p.feed([0x90, 36, 100, 38, 0]) == [
        Parsed("note36", 100 / 127, "button"),
        Parsed("note38", 0.0, "button"),
    ]


def test_sysex_and_system_common_are_skipped_and_cancel_running_status():
    p = MidiParser()
    assert p.feed([0xF0, 0x7E, 0x7F, 0x06, 0x01, 0xF7, 0xB0, 7, 9]) == [Parsed("cc7", 9 / 127, "continuous")]
    assert p.feed([0xF2, 0x10, 0x20]) == []  # song position: two data bytes, not a CC
    assert p.feed([7, 9]) == []  # running status was cancelled: stray data
    assert p.feed([0xF1, 0x33, 0xB0, 1, 2]) == [Parsed("cc1", 2 / 127, "continuous")]


# ---- 14-bit CC -----------------------------------------------------------------------------------------
HIRES = """
name = "hires"
match = []
[controls]
big = { cc = 1, bits = 14 }
other = { cc = 2, bits = 14, channel = 3 }
"""


def test_14bit_msb_then_lsb(tmp_path):
    p = MidiParser(make_profile(tmp_path, HIRES))
    msb, lsb = divmod(12345, 128)
    out = feed_all(p, cc(1, msb), cc(33, lsb))
    assert [e.control for e in out] == ["big", "big"]
    assert out[0].value == pytest.approx(msb * 128 / 16383)  # the MSB emits at once (LSB still 0)
    assert out[1] == Parsed("big", 12345 / 16383, "continuous")


def test_14bit_full_range_and_lsb_only_changes(tmp_path):
    p = MidiParser(make_profile(tmp_path, HIRES))
    assert feed_all(p, cc(1, 127), cc(33, 127))[-1].value == 1.0
    assert feed_all(p, cc(1, 0), cc(33, 0))[-1].value == 0.0
    assert p.feed(cc(33, 5)) == [Parsed("big", 5 / 16383, "continuous")]  # only the LSB changed


def test_14bit_lsb_before_msb_lands_exactly(tmp_path):
    p = MidiParser(make_profile(tmp_path, HIRES))
    feed_all(p, cc(1, 10), cc(33, 100))
    out = feed_all(p, cc(33, 7), cc(1, 20))
    assert out[-1] == Parsed("big", (20 * 128 + 7) / 16383, "continuous")


def test_14bit_msb_alone(tmp_path):
    p = MidiParser(make_profile(tmp_path, HIRES))
    assert p.feed(cc(1, 64)) == [Parsed("big", 64 * 128 / 16383, "continuous")]
    assert p.feed(cc(1, 127)) == [Parsed("big", 127 * 128 / 16383, "continuous")]


def test_14bit_halves_are_kept_per_channel_and_channel_bound_controls(tmp_path):
    p = MidiParser(make_profile(tmp_path, HIRES))
    feed_all(p, cc(1, 100, ch=1), cc(33, 0, ch=1))
    assert p.feed(cc(33, 1, ch=2)) == [Parsed("big", 1 / 16383, "continuous")]  # channel 2's MSB is still 0
    assert p.feed(cc(2, 3, ch=3)) == [Parsed("other", 3 * 128 / 16383, "continuous")]
    assert p.feed(cc(2, 3, ch=1)) == [Parsed("cc2", 3 / 127, "continuous")]  # "other" is channel 3 only
    assert p.feed(cc(34, 3, ch=1)) == [Parsed("cc34", 3 / 127, "continuous")]


# ---- NRPN / RPN ------------------------------------------------------------------------------------------
def test_nrpn_select_then_data_entry():
    p = MidiParser()
    out = feed_all(p, *nrpn(300, 8192))
    assert all(e.control == "nrpn300" and e.kind == "continuous" for e in out)
    assert len(out) == 2 and out[-1].value == 8192 / 16383  # emitted after each data-entry CC, none on select


def test_nrpn_parameter_lsb_before_msb():
    p = MidiParser()
    out = feed_all(p, *nrpn(1000, 16383, select="lsb-first"))
    assert out[-1] == Parsed("nrpn1000", 1.0, "continuous")


def test_nrpn_data_lsb_before_msb_lands_exactly():
    p = MidiParser()
    feed_all(p, *nrpn(300, 5000))
    out = feed_all(p, *nrpn(300, 12345, order="lsb-first"))
    assert [e.control for e in out] == ["nrpn300", "nrpn300"]
    assert out[-1].value == 12345 / 16383


def test_nrpn_values_are_kept_per_parameter_and_data_streams_without_reselecting():
    p = MidiParser()
    feed_all(p, *nrpn(1, 16383))
    feed_all(p, *nrpn(2, 0))
    assert feed_all(p, cc(99, 0), cc(98, 1), cc(38, 0))[-1] == Parsed("nrpn1", 127 * 128 / 16383, "continuous")
    assert feed_all(p, cc(6, 1), cc(38, 1), cc(6, 2))[-1].value == (2 * 128 + 1) / 16383


def test_data_entry_before_any_selection_is_a_plain_cc_and_rpn_null_deselects():
    p = MidiParser()
    assert p.feed(cc(6, 10)) == [Parsed("cc6", 10 / 127, "continuous")]
    assert p.feed(cc(38, 10)) == [Parsed("cc38", 10 / 127, "continuous")]
    out = feed_all(p, cc(101, 0), cc(100, 0), cc(6, 2), cc(38, 0))
    assert out[-1] == Parsed("rpn0", 256 / 16383, "continuous")  # pitch-bend sensitivity, 2 semitones
    assert feed_all(p, cc(101, 127), cc(100, 127), cc(6, 5)) == [Parsed("cc6", 5 / 127, "continuous")]


def test_nrpn_selection_is_per_channel_and_increments_are_ignored():
    p = MidiParser()
    feed_all(p, cc(99, 0, ch=1), cc(98, 7, ch=1))
    assert p.feed(cc(6, 1, ch=2)) == [Parsed("cc6", 1 / 127, "continuous")]
    assert p.feed(cc(96, 1, ch=1)) == []
    assert p.feed(cc(6, 1, ch=1)) == [Parsed("nrpn7", 128 / 16383, "continuous")]


def test_nrpn_named_by_a_profile_and_7bit_nrpn(tmp_path):
    prof = make_profile(
        tmp_path,
        """
        name = "n"
        match = []
        [controls]
        cutoff = { nrpn = 300 }
        coarse = { nrpn = 301, bits = 7 }
        """,
    )
    p = MidiParser(prof)
    assert feed_all(p, *nrpn(300, 16383))[-1] == Parsed("cutoff", 1.0, "continuous")
    assert feed_all(p, cc(99, 2), cc(98, 45), cc(6, 127)) == [Parsed("coarse", 1.0, "continuous")]
    assert p.feed(cc(38, 100)) == []  # a 7-bit NRPN reads only the data MSB


# ---- relative encoders -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("encoding", "sent", "steps"),
    [
        ("twos_complement", [1, 5, 63, 127, 123, 64], [1, 5, 63, -1, -5, -64]),
        ("binary_offset", [65, 70, 127, 63, 58, 0], [1, 6, 63, -1, -6, -64]),
        ("sign_magnitude", [1, 6, 63, 65, 70, 127], [1, 6, 63, -1, -6, -63]),
    ],
    ids=["twos-complement", "binary-offset", "sign-magnitude"],
)
def test_relative_encoders(tmp_path, encoding, sent, steps):
    prof = make_profile(
        tmp_path, f'name = "e"\nmatch = []\n[controls]\nenc1 = {{ cc = 16, relative = "{encoding}" }}\n'
    )
    p = MidiParser(prof)
    out = feed_all(p, *[cc(16, v) for v in sent])
    assert out == [Parsed("enc1", float(s), "relative") for s in steps]
    assert [decode_relative(v, encoding) for v in sent] == steps


def test_relative_zero_steps_emit_nothing(tmp_path):
    prof = make_profile(
        tmp_path, 'name = "e"\nmatch = []\n[controls]\nenc = { cc = 16, relative = "binary_offset" }\n'
    )
    assert MidiParser(prof).feed(cc(16, 64)) == []
    with pytest.raises(ValueError):
        decode_relative(1, "gray_code")


# ---- shipped profiles -----------------------------------------------------------------------------------
def test_every_shipped_profile_loads():
    ids = profile_ids()
    assert {
        "nanokontrol2",
        "xtouch_mini",
        "xtouch_mini_mc",
        "xtouch_mini_relative",
        "midimix",
        "generic16",
    } <= set(ids)
    for profile in load_profiles():
        assert profile.name and profile.controls
        assert len({c.name for c in profile.controls}) == len(profile.controls)


def test_shipped_maps():
    nano = load_profile("nanokontrol2")
    assert [nano.control(f"fader{i}").number for i in range(1, 9)] == list(range(8))
    assert [nano.control(f"knob{i}").number for i in range(1, 9)] == list(range(16, 24))
    assert nano.control("rec1").number == 64 and nano.control("rec1").kind == "button"
    mix = load_profile("midimix")
    assert len([c for c in mix.controls if c.name.startswith("knob")]) == 24
    assert [mix.control(f"fader{i}").number for i in range(1, 9)] + [mix.control("master").number] == [
        19, 23, 27, 31, 49, 53, 57, 61, 62,
    ]  # fmt: skip
    assert mix.control("mute1").source == "note" and mix.control("mute1").number == 1
    xt = load_profile("xtouch_mini")
    assert (
        xt.control("knob1").number == 1 and xt.control("fader").number == 9 and xt.control("button1").number == 8
    )
    assert load_profile("xtouch_mini_relative").control("knob1").relative == "twos_complement"
    mc = load_profile("xtouch_mini_mc")
    assert mc.control("knob1").relative == "sign_magnitude" and mc.control("fader").channel == 9
    gen = load_profile("generic16")
    assert [gen.control(f"fader{i}").number for i in range(1, 17)] == list(range(16))


@pytest.mark.parametrize(
    ("port", "profile_id"),
    [
        ("nanoKONTROL2:nanoKONTROL2 MIDI 1 20:0", "nanokontrol2"),
        ("nanoKONTROL2 SLIDER/KNOB", "nanokontrol2"),
        ("X-TOUCH MINI:X-TOUCH MINI MIDI 1 24:0", "xtouch_mini"),
        ("MIDI Mix:MIDI Mix MIDI 1 28:0", "midimix"),
        ("a2j:MIDI Mix [28] (capture): MIDI Mix MIDI 1", "midimix"),
        ("Midi Through:Midi Through Port-0 14:0", None),
    ],
)
def test_find_profile_by_port_name(port, profile_id):
    found = find_profile(port)
    assert (found.id if found else None) == profile_id


def test_find_profile_prefers_the_longest_match(tmp_path):
    a = parse_profile({"name": "a", "match": ["Mix"], "controls": {"x": {"cc": 1}}}, "a.toml")
    b = parse_profile({"name": "b", "match": ["MIDI Mix"], "controls": {"x": {"cc": 1}}}, "b.toml")
    assert find_profile("MIDI Mix MIDI 1", [a, b]) is b
    assert find_profile("Mixer", [a, b]) is a


def test_unknown_profile_id_lists_the_known_ones():
    with pytest.raises(ProfileError, match=r"no MIDI profile 'nanokontrol3'; known: .*nanokontrol2"):
        load_profile("nanokontrol3")
    assert PROFILE_DIR.is_dir()


# ---- profile-file errors ----------------------------------------------------------------------------------
ERRORS = {  # id: (the file, the key the message names, the problem it says, the fix it offers)
    "not-valid-toml": ('name = "x"\nmatch = [\n', "", "is not valid TOML", "fix the syntax"),
    "name-missing": ('match = ["x"]\n[controls]\na = { cc = 1 }\n', "name", "missing", "write e.g. name ="),
    "match-missing": ('name = "x"\n[controls]\na = { cc = 1 }\n', "match", "missing", "match = ["),
    "match-not-a-list": ('name = "x"\nmatch = "Box"\n[controls]\na = { cc = 1 }\n', "match", "list of non-empty strings", "match = ["),
    "unknown-top-level-key": (HEAD + "colour = 1\n[controls]\na = { cc = 1 }\n", "colour", "is not a profile key", "use only name"),
    "nrpn-not-a-bool": (HEAD + "nrpn = 1\n[controls]\na = { cc = 1 }\n", "nrpn", "true or false", "nrpn = false"),
    "channel-out-of-range": (HEAD + "channel = 17\n[controls]\na = { cc = 1 }\n", "channel", "not a MIDI channel", "1 to 16"),
    "controls-missing": (HEAD, "controls", "missing or empty", "add a [controls] table"),
    "controls-empty": (HEAD + "[controls]\n", "controls", "missing or empty", "add a [controls] table"),
    "control-not-a-table": (HEAD + "[controls]\nfader1 = 7\n", "controls.fader1", "must be a table", "fader1 = { cc = 7 }"),
    "control-name-with-a-space": (HEAD + '[controls]\n"fader 1" = { cc = 7 }\n', "controls.fader 1", "not a usable control name", "letters"),
    "control-name-reserved": (HEAD + "[controls]\n__status__ = { cc = 7 }\n", "controls.__status__", "not a usable control name", "letters"),
    "unknown-control-key": (HEAD + "[controls]\na = { cc = 1, colour = 2 }\n", "controls.a.colour", "not a control key", "use only cc"),
    "control-sends-no-message": (HEAD + "[controls]\na = { channel = 1 }\n", "controls.a", "says none of cc, note", "a = { cc = 7 }"),
    "control-sends-two-messages": (HEAD + "[controls]\na = { cc = 1, note = 2 }\n", "controls.a", "has both cc and note", "keep the one"),
    "cc-number-too-big": (HEAD + "[controls]\na = { cc = 128 }\n", "controls.a.cc", "128 is not a cc number", "from 0 to 127"),
    "cc-number-a-bool": (HEAD + "[controls]\na = { cc = true }\n", "controls.a.cc", "True is not a cc number", "from 0 to 127"),
    "note-number-negative": (HEAD + "[controls]\na = { note = -1 }\n", "controls.a.note", "not a note number", "from 0 to 127"),
    "nrpn-number-too-big": (HEAD + "[controls]\na = { nrpn = 16384 }\n", "controls.a.nrpn", "not a nrpn number", "from 0 to 16383"),
    "pitchbend-not-true": (HEAD + "[controls]\na = { pitchbend = 1 }\n", "controls.a.pitchbend", "must be true", "pitchbend = true"),
    "control-channel-zero": (HEAD + "[controls]\na = { cc = 1, channel = 0 }\n", "controls.a.channel", "not a MIDI channel", "1 to 16"),
    "relative-unknown-encoding": (HEAD + '[controls]\na = { cc = 1, relative = "gray" }\n', "controls.a.relative", "not an encoding", "one of"),
    "relative-on-a-note": (HEAD + '[controls]\na = { note = 1, relative = "binary_offset" }\n', "controls.a.relative", "only a CC", "remove"),
    "kind-not-one-a-cc-has": (HEAD + '[controls]\na = { cc = 1, kind = "toggle" }\n', "controls.a.kind", "not a kind a cc", "continuous"),
    "kind-not-one-a-note-has": (HEAD + '[controls]\na = { note = 1, kind = "continuous" }\n', "controls.a.kind", "not a kind a note", "button"),
    "kind-relative-without-an-encoding": (HEAD + '[controls]\na = { cc = 1, kind = "relative" }\n', "controls.a.kind", "needs its encoding", "relative ="),
    "kind-button-on-a-relative-encoder": (HEAD + '[controls]\na = { cc = 1, kind = "button", relative = "twos_complement" }\n', "controls.a.kind", "cannot be 'button'", "remove kind"),
    "bits-neither-7-nor-14": (HEAD + "[controls]\na = { cc = 1, bits = 12 }\n", "controls.a.bits", "not 7 or 14", "bits = 14"),
    "bits-14-on-a-cc-above-31": (HEAD + "[controls]\na = { cc = 40, bits = 14 }\n", "controls.a.bits", "MSB 0-31", "MSB's number"),
    "bits-14-on-a-note": (HEAD + "[controls]\na = { note = 4, bits = 14 }\n", "controls.a.bits", "no 14-bit form", "remove bits"),
    "bits-14-on-a-relative-encoder": (HEAD + '[controls]\na = { cc = 1, bits = 14, relative = "sign_magnitude" }\n', "controls.a.bits", "relative encoder is 7-bit", "remove bits"),
    "unipolar-on-a-cc": (HEAD + "[controls]\na = { cc = 1, unipolar = true }\n", "controls.a.unipolar", "only pitch bend", "remove"),
    "cc-99-selects-nrpn": (HEAD + "[controls]\na = { cc = 99 }\n", "controls.a.cc", "selects NRPN/RPN", "nrpn = false"),
    "two-controls-on-one-cc": (HEAD + "[controls]\na = { cc = 7 }\nb = { cc = 7 }\n", "controls.b.cc", "already controls.a", "its own message"),
    "cc-is-the-lsb-of-a-14bit-control": (HEAD + "[controls]\na = { cc = 1, bits = 14 }\nb = { cc = 33 }\n", "controls.b.cc", "LSB of the 14-bit controls.a", "pick another number"),
    "14bit-control-takes-an-lsb-in-use": (HEAD + "[controls]\nb = { cc = 33 }\na = { cc = 1, bits = 14 }\n", "controls.a.bits", "which controls.b uses", "remove bits = 14"),
}  # fmt: skip


@pytest.mark.parametrize(("text", "key", "problem", "fix"), list(ERRORS.values()), ids=list(ERRORS))
def test_profile_file_errors_name_the_file_the_key_and_a_fix(tmp_path, text, key, problem, fix):
    path = tmp_path / "box.toml"
    path.write_text(text)
    with pytest.raises(ProfileError) as info:
        load_profile(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: {key}: " if key else f"{path}: "), msg
    assert problem in msg and fix in msg, msg
    assert "\n" not in msg and msg.index(problem) < msg.index("; ") < msg.index(fix), msg  # the problem; the fix


def test_missing_profile_file(tmp_path):
    with pytest.raises(ProfileError, match=r"nothere\.toml: cannot be read"):
        load_profile(tmp_path / "nothere.toml")


def test_an_edited_profile_file_is_read_again(tmp_path):
    path = tmp_path / "edit.toml"
    path.write_text(HEAD + "[controls]\na = { cc = 7 }\n")
    assert load_profile(path).control("a").number == 7
    import os

    path.write_text(HEAD + "[controls]\na = { cc = 8 }\n")
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    assert load_profile(path).control("a").number == 8
