"""The window's text fits: every row the help overlay, the panel (sliders and devices) and the status line draw lies
inside its box, and every box inside the window, at 1280x720 and at 1920x1080; the device panel lists each
device's mapped controls with their values, bounded to the panel with "and N more"."""

from __future__ import annotations

import time

import numpy as np
import pytest

from puppet.studio.ui import ELLIPSIS, KEYS, Rect, fit_text, help_layout, wrap_text

FADERS = 60
"""Controls of the first simulated device: more than the panel has rows for, at either size."""


def _fonts():
    pygame = pytest.importorskip("pygame")
    pygame.font.init()
    fonts = {False: pygame.font.Font(None, int(15 * 1.3)), True: pygame.font.Font(None, int(15 * 1.1))}
    return lambda s, small=False: fonts[small].size(s)  # the overlay's fonts, as puppet.studio.overlay makes them


def _mapping_text() -> str:
    out = ["version = 1", 'name = "many controls"', "[poses]", "smile = { pc3 = -1.0 }"]
    for i in range(FADERS):
        out += ["[[map]]", f'control = "fader{i + 1}"', f'target = "pc{i % 3 + 1}"', 'device = "sim:many"']
    out += ["[[map]]", 'controls = ["knob1", "knob2"]', 'targets = ["pc1", "pc2"]', 'device = "sim:few"']
    out += ["[[map]]", 'control = "button1"', 'target = "pose:smile"', 'button = "toggle"', 'device = "sim:few"']
    return "\n".join(out) + "\n"


def _script(name: str, controls: dict[str, float]) -> str:
    out = ["version = 1", f'name = "{name}"', "rate = 60"]
    for control, value in controls.items():
        out += ["[[control]]", f'name = "{control}"', 'wave = "constant"', f"offset = {value}"]
    return "\n".join(out) + "\n"


def _inside(inner: Rect, outer: Rect) -> bool:
    return inner.inside(outer)


# ------------------------------------------------------------------------------------------------ no display
def test_fit_text_cuts_with_an_ellipsis_to_the_width():
    measure = _fonts()
    long = "record: a count-in, then a take; over a take, a pass of the mapped components"
    assert fit_text(long, 10_000, measure) == long
    cut = fit_text(long, 200, measure)
    assert cut.endswith(ELLIPSIS) and long.startswith(cut[:-1]) and measure(cut)[0] <= 200
    assert fit_text(long, 1, measure) == ""
    lines = wrap_text(long, 200, measure)
    assert len(lines) > 1 and all(measure(line)[0] <= 200 for line in lines)
    assert " ".join(lines) == long


@pytest.mark.parametrize("size", [(1280, 720), (1920, 1080), (640, 360), (420, 240)])
def test_the_help_overlay_fits_its_rows_in_any_window(size):
    measure = _fonts()
    box = help_layout(*size, measure)
    assert _inside(box.rect, Rect(0, 0, *size))
    for row in box.rows:
        assert _inside(row.rect, box.rect), (row.text, row.rect, box.rect)
        assert (row.rect.w, row.rect.h) == measure(row.text or " ", row.small)
    texts = [r.text for r in box.rows]
    if size[0] >= 1280:  # room for every key and its whole description on one line, in the large font
        assert all(k in texts and d in texts for k, d in KEYS) and not any(r.small for r in box.rows)
    else:  # wrapped, smaller, or cut short with a note of how many keys are left out
        assert any(r.small for r in box.rows) or len(texts) > 1 + 2 * len(KEYS)
        if size[1] < 400:
            assert any("more keys" in t for t in texts)


def test_mapped_controls_lists_each_control_with_its_value():
    from devices.events import ControlEvent
    from puppet.live.evaluator import MappingState
    from puppet.live.mapping import parse_mapping
    from puppet.studio.state import mapped_controls

    mapping = parse_mapping(_mapping_text(), k=7)
    state = MappingState(mapping, 7)
    few = mapped_controls(mapping, state, "sim:few")
    assert [(c.control, c.target) for c in few] == [("knob1", "PC1"), ("knob2", "PC2"), ("button1", "pose smile")]
    assert [c.reading for c in few] == ["--", "--", "off"]  # nothing sent yet
    for ev in (
        ControlEvent("sim:few", "knob2", 0.25, 0.0),
        ControlEvent("sim:few", "button1", 1.0, 0.0, "button"),
    ):
        state.feed(ev.device, ev.control, ev.value, ev.kind)
    few = mapped_controls(mapping, state, "sim:few")
    assert [c.reading for c in few] == ["--", "0.25", "on"]
    assert few[1].label == "knob2 -> PC2"
    many = mapped_controls(mapping, state, "sim:many")
    assert len(many) == FADERS and many[3].target == "PC1"  # the entries for the other device are left out


# ------------------------------------------------------------------------------------------------ the window
@pytest.fixture(scope="module")
def stage():
    from puppet.live.stage import open_stage
    from puppet.resources import synthetic_capture_path

    return open_stage(synthetic_capture_path())


@pytest.fixture(params=[(1280, 720), (1920, 1080)], ids=["1280x720", "1920x1080"])
def win(request, egl, stage, tmp_path):
    from puppet.live.mapping import parse_mapping
    from puppet.live.rig import LiveRig
    from puppet.studio.window import StudioWindow

    many = tmp_path / "many.toml"
    many.write_text(_script("many", {f"fader{i + 1}": round(0.01 * (i + 1), 2) for i in range(FADERS)}))
    few = tmp_path / "few.toml"
    few.write_text(_script("few", {"knob1": 0.75, "knob2": 0.5, "button1": 1.0}))
    mapping = parse_mapping(_mapping_text(), k=stage.model.k)
    rig = LiveRig(stage.model, [f"sim://{many}", f"sim://{few}"], mapping)
    w = StudioWindow(
        stage.model, stage.new_face, stage.scores, stage.rate, size=request.param, offscreen=True,
        clock=lambda: 0.0, rig=rig, adaptive=False,
    )  # fmt: skip
    yield w
    w.close()


def _settle(win) -> None:
    """Draw until both simulated devices' values have reached the mapping."""
    from puppet.studio.state import mapped_controls

    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        win.snapshot()
        rig = win.rig
        readings = [mapped_controls(rig.mapping, rig.engine.state, d.name) for d in rig.devices]
        if all(c.reading not in ("--", "off") for r in readings for c in r):
            return
        time.sleep(0.02)
    pytest.fail("the simulated devices' values did not arrive")


def test_every_text_row_lies_inside_its_box_and_every_box_inside_the_window(win):
    _settle(win)
    win.show_help = True
    win.edit_mode = True
    win.say("a very long message in the status line, " * 8)
    win.snapshot()
    window = Rect(0, 0, *win.size)
    boxes = win.text_layout()
    assert {b.name for b in boxes} == {"panel", "status", "edit", "help"}
    laid_out = set()
    for box in boxes:
        assert _inside(box.rect, window), (box.name, box.rect)
        for row in box.rows:
            assert _inside(row.rect, box.rect), (box.name, row.text, row.rect, box.rect)
            assert (row.rect.w, row.rect.h) == win.measure(row.text or " ", row.small)
            laid_out.add((row.text, round(row.rect.x), round(row.rect.y)))
    # what was drawn is what was laid out: no text drawn outside the layout's data
    drawn = {(s, round(x), round(y)) for s, x, y, *_ in win.overlay.drawn}
    assert drawn == laid_out
    status = next(b for b in boxes if b.name == "status")
    assert status.rows[0].text.endswith(ELLIPSIS) and status.rows[1].text == "H: keys"
    assert status.rows[0].rect.x + status.rows[0].rect.w < status.rows[1].rect.x  # the hint is not overdrawn
    help_texts = [r.text for r in next(b for b in boxes if b.name == "help").rows]
    assert all(k in help_texts and d in help_texts for k, d in KEYS)


def test_the_device_panel_lists_every_devices_controls_with_values(win):
    _settle(win)
    panel = next(b for b in win.text_layout() if b.name == "panel")
    texts = [r.text for r in panel.rows]
    assert "sim:many" in texts and "sim:few" in texts
    # the second device's controls, their values read from the mapping's state
    for label, value in (("knob1 -> PC1", "0.75"), ("knob2 -> PC2", "0.50"), ("button1 -> pose smile", "on")):
        assert label in texts and value in texts
    # the first device's controls, as many as the panel has room for, then how many more
    assert "fader1 -> PC1" in texts and "0.01" in texts
    shown = [t for t in texts if t.startswith("fader") and "->" in t]
    more = [t for t in texts if t.startswith("and ") and t.endswith(" more")]
    assert len(more) == 1 and int(more[0].split()[1]) == FADERS - len(shown)
    assert len(shown) >= (10 if win.size[1] <= 720 else 30)
    bottom = max(r.rect.y + r.rect.h for r in panel.rows)
    assert bottom <= panel.rect.y + panel.rect.h


def test_render_window_with_the_help_overlay(egl, tmp_path):
    from PIL import Image

    from puppet.cli.main import main
    from puppet.resources import synthetic_capture_path

    size = ["--size", "640x360", "--capture", str(synthetic_capture_path())]
    assert main(["render", "--window", "-o", str(tmp_path / "plain.png"), *size]) == 0
    assert main(["render", "--window", "--help-overlay", "-o", str(tmp_path / "help.png"), *size]) == 0
    plain = np.asarray(Image.open(tmp_path / "plain.png")).astype(int)
    shown = np.asarray(Image.open(tmp_path / "help.png")).astype(int)
    assert plain.shape == shown.shape == (360, 640, 3)
    centre = (slice(150, 210), slice(250, 390))
    assert shown[centre].mean() < plain[centre].mean() - 20  # the overlay's dark box over the faces
