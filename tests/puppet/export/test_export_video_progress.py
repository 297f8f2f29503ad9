"""``facepuppet export --to x.mp4``: the length said up front and the frames reported are the video's (at --fps,
not the take's count), and a stopped export leaves a video that plays."""

from __future__ import annotations

import os
import re
import signal
import time

import numpy as np
import pytest

from puppet.cli.main import main as cli_main
from puppet.takes.take import Take
from tests.interrupt import interrupt

imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")


@pytest.fixture(scope="module")
def model():
    from puppet.capture.formats import read_capture
    from puppet.face.fit import build_model
    from puppet.resources import synthetic_capture_path

    fitted, _ = build_model(read_capture(synthetic_capture_path()))
    return fitted


def _take(model, seconds: float, rate: float) -> Take:
    t = np.arange(int(round(seconds * rate))) / rate
    c = 1.5 * np.sin(2 * np.pi * 0.4 * t[:, None] + np.arange(model.k)[None, :])
    return Take(t, c, metadata={"rate": rate, "slate": "scene1 take1", "model_sha256": model.hash(), "k": model.k})


@pytest.fixture
def files(model, tmp_path):
    model_path = tmp_path / "model.npz"
    model.save(model_path)
    return model_path


def test_export_at_another_fps_reports_the_frames_it_rendered(egl, model, files, tmp_path, capsys):
    from puppet.takes.journal import write_take

    src = write_take(_take(model, 2.0, 60.0), tmp_path / "take.take")  # 120 frames at 60 Hz
    out = tmp_path / "take.mp4"
    argv = ["export", str(src), "--to", str(out), "--model", str(files), "--fps", "30", "--single"]
    assert cli_main([*argv, "--size", "64x48", "--levels", "1"]) == 0
    said = capsys.readouterr().out.splitlines()
    assert said[0].startswith(f"rendering {out}: 60 frames at 30 fps (2.00 s of video)"), said
    assert said[-1].startswith(f"{out}: 60 frames at 30 fps, 2.00 s (the take's 120 frames at 60 Hz, sampled)")
    frames, secs = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert frames == 60
    assert secs == pytest.approx(2.0, abs=0.05)


def test_export_at_the_take_rate_reports_its_frames(egl, model, files, tmp_path, capsys):
    from puppet.takes.journal import write_take

    src = write_take(_take(model, 1.0, 30.0), tmp_path / "take.take")
    out = tmp_path / "take.mp4"
    argv = ["export", str(src), "--to", str(out), "--model", str(files), "--single", "--size", "64x48"]
    assert cli_main([*argv, "--levels", "1"]) == 0
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.startswith(f"{out}: 30 frames at 30 fps, 1.00 s, ") and "sampled" not in last
    assert imageio_ffmpeg.count_frames_and_secs(str(out))[0] == 30


def test_a_stopped_export_leaves_a_playable_video(egl, model, files, tmp_path):
    from puppet.takes.journal import write_take

    src = write_take(_take(model, 300.0, 30.0), tmp_path / "long.take")  # 9000 frames: minutes to render
    out = tmp_path / "long.mp4"
    argv = ["export", str(src), "--to", str(out), "--model", str(files), "--single", "--size", "64x48"]
    code, stdout, err = interrupt(tmp_path, signal.SIGTERM, *argv, "--levels", "1")
    assert code == 143, stdout + err
    said = re.search(
        rf"^interrupted: {re.escape(str(out))} holds (\d+) frames \(([\d.]+) s\) of 9000$", stdout, re.M
    )
    assert said, stdout
    assert imageio_ffmpeg.count_frames_and_secs(str(out))[0] == int(said[1]) > 0


# ---------------------------------------------------------------------------------------------------- the signals
def test_a_signal_asks_the_loop_to_stop_between_frames():
    from puppet.export.video import Interrupted, StopSignals

    old = signal.getsignal(signal.SIGTERM)
    with StopSignals() as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)  # the handler has run: it only noted the signal
        assert stop.requested
        with pytest.raises(Interrupted) as info:
            stop.check()
    assert info.value.status == 143
    assert signal.getsignal(signal.SIGTERM) is old  # the old handler is back


def test_a_second_ctrl_c_stops_at_once():
    from puppet.export.video import Interrupted, StopSignals

    with StopSignals() as stop, pytest.raises(KeyboardInterrupt) as info:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
        assert stop.signum == signal.SIGINT
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
    assert not isinstance(info.value, Interrupted)


def test_work_with_no_loop_is_stopped_where_it_is():
    from puppet.export.video import Interrupted, StopSignals

    with pytest.raises(Interrupted) as info, StopSignals(immediate=True):
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)
    assert info.value.status == 143 and isinstance(info.value, KeyboardInterrupt)


def test_the_interrupted_line():
    from puppet.export.video import Interrupted

    assert (
        Interrupted(signal.SIGINT, "x.mp4", 45, 900, 30).summary()
        == "interrupted: x.mp4 holds 45 frames (1.50 s) of 900"
    )
    assert (
        Interrupted(signal.SIGINT, "x.mp4", 0, 900, 30).summary()
        == "interrupted: x.mp4 not written (0 frames of 900)"
    )
    assert Interrupted(signal.SIGINT).status == 130
