"""The live commands as a user runs them: monitor with a log, replay of that log, learn, and the window with a
simulated device and the keyboard fader box."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[3]
SIM = ROOT / "mappings" / "sim_demo.toml"


def run(*args, check=True):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY",)}
    proc = subprocess.run(
        [sys.executable, "-m", "puppet.cli", *args], capture_output=True, text=True, env=env, cwd=ROOT
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"facepuppet {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


def test_monitor_logs_events_that_replay_plays_back(tmp_path):
    log = tmp_path / "perf.jsonl"
    proc = run("monitor", f"sim://{SIM}", "--seconds", "0.6", "--log", str(log))
    assert "fader1" in proc.stdout
    records = [json.loads(line) for line in log.read_text().splitlines()]
    assert {"device", "control", "value", "t", "kind"} <= set(records[1])
    assert sum(r["control"] == "fader2" for r in records) >= 20
    again = run("monitor", f"replay://{log}", "--seconds", "0.8")
    assert again.stdout.count("fader2") >= 20


def test_learn_writes_a_mapping_entry(tmp_path):
    script = tmp_path / "ramp.toml"
    script.write_text('version = 1\n[[control]]\nname = "still"\nwave = "constant"\noffset = 0.3\n'
                      '[[control]]\nname = "knob7"\nwave = "ramp"\nstart = 0.2\nend = 0.9\nbegin = 0.1\nfinish = 0.6\n')  # fmt: skip
    out = tmp_path / "learned.toml"
    proc = run("learn", "--device", f"sim://{script}", "--target", "pc2", "--mapping", str(out), "--seconds", "5")
    assert "knob7 -> pc2" in proc.stdout
    from puppet.live.mapping import load_mapping

    m = load_mapping(out, k=6)
    assert m.entries[0].controls == ("knob7",) and m.entries[0].targets == ("pc2",)
    run("learn", "--device", f"sim://{script}", "--target", "pc1", "--mapping", str(out), "--seconds", "5")
    assert len(load_mapping(out).entries) == 2


def test_bad_device_and_mapping_are_one_line_errors(tmp_path):
    proc = run("monitor", "midi//oops", "--seconds", "0.1", check=False)
    assert proc.returncode == 2 and "not a device spec" in proc.stderr and "Traceback" not in proc.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text('version = 1\n[[map]]\ncontrol = "a"\ntarget = "pc99"\n')
    proc = run("perform", "--device", f"sim://{SIM}", "--mapping", str(bad), check=False)
    assert proc.returncode == 2
    assert "bad.toml:4: map[0].target" in proc.stderr and "Traceback" not in proc.stderr


@pytest.fixture
def window(xvfb):
    from puppet.live.rig import LiveRig
    from puppet.live.stage import open_stage
    from puppet.resources import synthetic_capture_path
    from puppet.studio.window import StudioWindow

    made = []

    def make(specs, mapping):
        ses = open_stage(synthetic_capture_path())
        rig = LiveRig(ses.model, specs, mapping, wait=True)
        w = StudioWindow(ses.model, ses.new_face, ses.scores, ses.rate, vsync=False, rig=rig)
        made.append(w)
        return w

    yield make
    for w in made:
        w.close()


def test_window_follows_a_simulated_device(window):
    import time

    from devices.sim import load_script

    win = window([f"sim://{SIM}"], ROOT / "mappings" / "sim_default.toml")
    win.state.playback.seek(100)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and not win.rig.active[:3].all():
        win.snapshot()
        time.sleep(0.02)
    c = win.coefficients()
    assert win.rig.active[:3].all() and not win.rig.active[3:].any()
    # the undriven components still follow the capture
    np.testing.assert_allclose(c[3:], win.model.clamp(win.state.raw())[3:])
    np.testing.assert_allclose(win.state.raw()[3:], win.state.playback.scores[100][3:])
    # the lateral jaw (pc2) follows fader2, a slow sine, through an s-curve onto -2..2
    script = load_script(SIM)
    assert -2.0 <= c[1] <= 2.0
    status = win.rig.status()
    assert status[0].status == "open" and status[0].last
    assert script.controls[1].name == "fader2"


def test_keyboard_fader_box_moves_the_jaw(window):
    import time

    win = window(["keyboard://"], ROOT / "mappings" / "keyboard_default.toml")
    pg = win.pygame
    win.snapshot([pg.event.Event(pg.KEYDOWN, key=pg.K_1, mod=0, unicode="1", scancode=0)])
    t_end = time.monotonic() + 0.6
    while time.monotonic() < t_end:
        win.snapshot()
        time.sleep(0.01)
    up = win.coefficients()[0]
    win.snapshot([pg.event.Event(pg.KEYUP, key=pg.K_1, mod=0, unicode="1", scancode=0)])
    assert win.rig.active[0]
    assert up > 0.5  # fader1 rose from the middle: +sigma on pc1


def test_calibrate_over_a_pty(tmp_path):
    import pty
    import threading
    import time
    import tty

    master, slave = pty.openpty()
    tty.setraw(master)
    stop = threading.Event()

    def sensor():
        i = 0
        while not stop.is_set():
            a = 200 + (i % 50) * 12  # 200 .. 788
            os.write(master, f"{a},{900 - a}\n".encode())
            i += 1
            time.sleep(0.005)

    writer = threading.Thread(target=sensor, daemon=True)
    writer.start()
    out = tmp_path / "glove.toml"
    try:
        proc = run(
            "calibrate", f"serial://{os.ttyname(slave)}?channels=thumb,index", "--seconds", "1.5", "-o", str(out)
        )
    finally:
        stop.set()
        writer.join()
        os.close(master)
        os.close(slave)
    assert "calibration written" in proc.stdout
    from devices.serial_parse import Calibration

    cal = Calibration.load(out)
    lo, hi = cal.controls["thumb"].raw_min, cal.controls["thumb"].raw_max
    assert 190 < lo < 260 and 730 < hi < 800
    assert cal.controls["index"].raw_max < 720


def test_the_keyboard_without_a_window_is_an_error_that_says_where_it_works(tmp_path):
    # the keyboard fader box reads the studio window's keys: headless, it would record silence
    for args in (["record", "--device", "keyboard://", "--seconds", "1", "-o", str(tmp_path / "k.take")],
                 ["monitor", "keyboard://", "--seconds", "0.2"]):  # fmt: skip
        proc = run(*args, check=False)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert "keyboard" in proc.stderr and "window" in proc.stderr and "perform" in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "k.take").exists()


def test_perform_headless_with_a_device_renders_the_live_performance(tmp_path):
    # the device drives the video (a take recorded live, then rendered), not the capture's playback
    import imageio_ffmpeg

    def frames(path):
        gen = imageio_ffmpeg.read_frames(str(path))
        meta = next(gen)
        w, h = meta["size"]
        return np.stack([np.frombuffer(f, np.uint8).reshape(h, w, 3) for f in gen])

    base = ["perform", "--headless", "--seconds", "1.5", "--size", "96x64", "--library", str(tmp_path / "takes")]
    live = run(*base, "--device", f"sim://{SIM}", "-o", str(tmp_path / "live.mp4"))
    assert "recording live" in live.stdout and "45 frames at 30 fps" in live.stdout, live.stdout
    take = tmp_path / "takes" / "live.take"
    assert take.is_file()
    from puppet.takes.journal import load_take

    t = load_take(take)
    assert t.n_frames == 90 and np.ptp(t.coeffs[:, 0]) > 0.1  # the simulated fader moved PC1
    run(*base, "-o", str(tmp_path / "playback.mp4"))
    a, b = frames(tmp_path / "live.mp4"), frames(tmp_path / "playback.mp4")
    assert len(a) == 45 and len(b) == 45
    assert np.abs(a.astype(int) - b).mean() > 0.5  # not the playback
    assert np.abs(np.diff(a.astype(int), axis=0)).mean() > 0.05  # the face moves
    proc = run("perform", "--headless", "--device", "keyboard://", "-o", str(tmp_path / "k.mp4"), check=False)
    assert proc.returncode == 2 and "keyboard" in proc.stderr and "Traceback" not in proc.stderr


def test_record_for_zero_seconds_opens_everything_and_writes_no_take(tmp_path):
    take = tmp_path / "zero.take"
    proc = run("record", "--device", f"sim://{SIM}", "--seconds", "0", "-o", str(take))
    assert "ready: sim:" in proc.stdout and "no take written" in proc.stdout
    assert not take.exists()
    # a bad device is still said, and a negative length refused, each as one line
    proc = run("record", "--device", "midi://no-such-port-here", "--seconds", "0", check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    proc = run("record", "--device", f"sim://{SIM}", "--seconds", "-1", check=False)
    assert proc.returncode == 2 and "--seconds must be 0" in proc.stderr and "Traceback" not in proc.stderr
