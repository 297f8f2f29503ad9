"""A long ``facepuppet render`` says its length, shows its progress, and stops cleanly on Ctrl+C and SIGTERM
(real subprocesses, real signals); ``--frame`` and ``--coeffs`` mean one thing in render, the window and perform."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from puppet.resources import synthetic_capture_path
from tests.interrupt import interrupt

imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
SYN = str(synthetic_capture_path())


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}


def run(*args: str) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [sys.executable, "-m", "puppet.cli", *args], capture_output=True, text=True, env=_env(), timeout=300
    )
    assert proc.returncode == 0, f"facepuppet {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}"
    return proc


def _interrupt(tmp_path, signum: int, *args: str) -> tuple[int, str, str]:
    return interrupt(tmp_path, signum, *args)


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_stopped_render_leaves_a_playable_mp4_and_says_how_much(egl, tmp_path, signum, status):
    """The default capture (the whole of it: no --seconds), stopped part way, by a polite kill or by Ctrl+C."""
    video = tmp_path / "out.mp4"
    code, out, err = _interrupt(tmp_path, signum, "render", "-o", str(video), "--size", "96x64")
    assert code == status, out + err
    assert "Traceback" not in err
    lines = [line for line in out.splitlines() if line.startswith("interrupted:")]
    assert len(lines) == 1, out
    said = re.fullmatch(
        rf"interrupted: {re.escape(str(video))} holds (\d+) frames \(([\d.]+) s\) of (\d+)", lines[0]
    )
    assert said, lines[0]
    frames, seconds, total = int(said[1]), float(said[2]), int(said[3])
    assert 0 < frames < total
    assert seconds == pytest.approx(frames / 30.0, abs=0.01)
    assert f"rendering {video}: {total} frames at 30 fps" in out  # the up-front line named the same total
    # the file plays: ffmpeg finds its index and every frame the line says it holds
    count, secs = imageio_ffmpeg.count_frames_and_secs(str(video))
    assert count == frames
    assert secs == pytest.approx(frames / 30.0, abs=0.05)
    reader = imageio_ffmpeg.read_frames(str(video))
    meta = next(reader)
    assert tuple(meta["size"]) == (96, 64)
    assert sum(1 for _ in reader) == frames


def test_a_stopped_window_video_plays_too(egl, tmp_path):
    video = tmp_path / "studio.mp4"
    args = ("render", "--window", "-o", str(video), "--capture", SYN, "--size", "320x180")
    code, out, err = _interrupt(tmp_path, signal.SIGTERM, *args)
    assert code == 143, out + err
    said = re.search(r"interrupted: .* holds (\d+) frames", out)
    assert said, out
    assert imageio_ffmpeg.count_frames_and_secs(str(video))[0] == int(said[1]) > 0


def test_a_video_says_its_length_before_it_renders(egl, tmp_path):
    video = tmp_path / "take.mp4"
    proc = run("render", "-o", str(video), "--capture", SYN, "--seconds", "1.5", "--fps", "20", "--size", "64x48")
    first = proc.stdout.splitlines()[0]
    assert first.startswith(f"rendering {video}: 30 frames at 20 fps (1.50 s of video)"), proc.stdout
    assert imageio_ffmpeg.count_frames_and_secs(str(video))[0] == 30
    # stderr is no terminal here: the progress is plain lines, and the last says the job is done
    assert f"rendering {video.name}: 30/30 frames (100%), done in " in proc.stderr


# ---------------------------------------------------------------------------------------------------- --frame, --coeffs
@pytest.fixture(scope="module")
def stage():
    from puppet.live.stage import open_stage

    return open_stage(SYN)


def test_coeffs_with_frame_override_the_listed_components_of_that_frame(stage):
    from puppet.cli.studio import pose_from

    k, scores = stage.model.k, stage.scores
    c = pose_from(40, "2.2", scores, k).coefficients(scores)
    expected = scores[40].astype(np.float32).copy()
    expected[0] = 2.2
    np.testing.assert_array_equal(c, expected)
    c = pose_from(40, "2.2,0", scores, k).coefficients(scores)  # a listed 0 is held at 0
    expected[1] = 0.0
    np.testing.assert_array_equal(c, expected)
    np.testing.assert_array_equal(pose_from(40, None, scores, k).coefficients(scores), scores[40])


def test_coeffs_alone_are_the_whole_vector(stage):
    from puppet.cli.studio import pose_from

    k, scores = stage.model.k, stage.scores
    c = pose_from(None, "2.2,-1", scores, k).coefficients(scores)
    np.testing.assert_array_equal(c, np.r_[2.2, -1.0, np.zeros(k - 2)].astype(np.float32))
    np.testing.assert_array_equal(pose_from(None, None, scores, k).coefficients(scores), scores[0])


def test_a_frame_outside_the_capture_is_one_line(stage):
    from puppet.cli.studio import pose_from
    from puppet.errors import UsageError

    with pytest.raises(UsageError, match=rf"--frame {len(stage.scores)} is outside the capture"):
        pose_from(len(stage.scores), "1", stage.scores, stage.model.k)


@pytest.mark.parametrize(("frame", "coeffs"), [(40, "2.2"), (None, "2.2"), (40, None), (7, "0,1.5,-1")])
def test_the_window_shows_what_render_draws(stage, frame, coeffs):
    """``render --window`` (and ``perform``) put the studio at the same coefficients as ``render``'s picture."""
    from puppet.cli.studio import hold_pose, pose_from
    from puppet.live.playback import Playback
    from puppet.studio.state import StudioState

    model, scores = stage.model, stage.scores
    pose = pose_from(frame, coeffs, scores, model.k)
    state = StudioState(model, Playback(scores, stage.rate))
    hold_pose(state, pose)
    assert state.playback.frame == (frame or 0)
    np.testing.assert_allclose(state.coefficients(), model.clamp(pose.coefficients(scores)), atol=1e-6)


def test_perform_takes_frame_and_coeffs_with_the_same_meaning():
    from puppet.cli.main import build_parser

    args = build_parser().parse_args(["perform", "--frame", "40", "--coeffs", "2.2"])
    assert (args.frame, args.coeffs) == (40, "2.2")
    assert build_parser().parse_args(["perform"]).frame is None


def test_render_frame_and_coeffs_is_that_frame_with_pc1_held(egl, stage, tmp_path):
    held, alone = tmp_path / "held.png", tmp_path / "alone.png"
    proc = run(
        "render", "-o", str(held), "--capture", SYN, "--frame", "40", "--coeffs", "2.2", "--size", "160x120"
    )
    run("render", "-o", str(alone), "--capture", SYN, "--coeffs", "2.2", "--size", "160x120")
    said = [float(v) for v in proc.stdout.split("coefficients", 1)[1].split(",")]
    expected = stage.scores[40].astype(np.float64)
    expected[0] = 2.2
    np.testing.assert_allclose(said, stage.model.clamp(expected), atol=0.006)  # printed to two decimals
    a = np.asarray(Image.open(held)).astype(int)
    b = np.asarray(Image.open(alone)).astype(int)
    assert np.abs(a - b).mean() > 0.2  # the frame's other components show
