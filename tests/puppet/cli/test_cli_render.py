"""``facepuppet render`` and ``facepuppet perform --headless`` as a user runs them, offscreen through EGL."""

import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from puppet.resources import synthetic_capture_path

imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
SYN = str(synthetic_capture_path())  # the paper's 39-marker face: the render mechanics, quickly


def run(*args, env=None, check=True):
    base = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    base.update(env or {})
    proc = subprocess.run([sys.executable, "-m", "puppet.cli", *args], capture_output=True, text=True, env=base)
    if check and proc.returncode != 0:
        raise AssertionError(f"facepuppet {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


def test_render_png_of_coefficients(egl, tmp_path):
    run("render", "-o", str(tmp_path / "mean.png"), "--coeffs", "0", "--size", "320x240")
    run("render", "-o", str(tmp_path / "open.png"), "--coeffs", "3", "--size", "320x240")
    a = np.asarray(Image.open(tmp_path / "mean.png"))
    b = np.asarray(Image.open(tmp_path / "open.png"))
    assert a.shape == (240, 320, 3)
    assert np.abs(a.astype(int) - b.astype(int)).mean() > 0.5


def test_render_writes_the_format_its_extension_names(egl, tmp_path):
    run("render", "-o", str(tmp_path / "a.jpg"), "--coeffs", "1", "--size", "160x120")
    run("render", "-o", str(tmp_path / "a.png"), "--coeffs", "1", "--size", "160x120")
    jpg, png = Image.open(tmp_path / "a.jpg"), Image.open(tmp_path / "a.png")
    assert jpg.format == "JPEG" and png.format == "PNG" and jpg.size == png.size == (160, 120)
    # the same picture, give or take JPEG's loss
    assert np.abs(np.asarray(jpg).astype(int) - np.asarray(png).astype(int)).mean() < 6


def test_render_mp4_has_the_right_frames_and_duration(egl, tmp_path):
    out = tmp_path / "take.mp4"
    run("render", "-o", str(out), "--capture", SYN, "--seconds", "1", "--fps", "24", "--size", "320x240")
    frames, secs = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert frames == 24
    assert secs == pytest.approx(1.0, abs=0.05)
    # the 15 fps capture in a 24 fps video: in-between frames, so no frame repeats the one before
    reader = imageio_ffmpeg.read_frames(str(out))
    next(reader)
    video = [np.frombuffer(f, dtype=np.uint8) for f in reader]
    assert all(np.any(a != b) for a, b in zip(video, video[1:], strict=False))


def test_perform_headless_renders_the_default_capture(egl, tmp_path):
    """The quick start without a display: the real performance on the realistic head, as a video."""
    out = tmp_path / "perf.mp4"
    run("perform", "--headless", "--seconds", "1", "--fps", "30", "-o", str(out), "--size", "320x240")
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert frames == 30
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    assert meta["size"] == (320, 240)
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(240, 320, 3).astype(int) for f in reader]
    assert max(np.abs(f - frames[0]).mean() for f in frames[1:]) > 0.2  # the face moves
    # the real performance on the head moves in every frame of the video: no frame repeats the one before
    assert all(np.abs(b - a).max() > 0 for a, b in zip(frames, frames[1:], strict=False))


def test_render_window_picture(egl, tmp_path):
    out = tmp_path / "studio.png"
    run("render", "--window", "-o", str(out), "--capture", SYN, "--coeffs", "2", "--size", "960x540")
    img = np.asarray(Image.open(out))
    assert img.shape == (540, 960, 3)
    panel = img[:, :150].astype(int)
    faces = img[:, 300:].astype(int)
    assert ((faces[..., 0] - faces[..., 2]) > 40).mean() > 0.05  # skin and fur
    assert panel.std() > 5  # the sliders and their labels


def test_perform_without_a_display_says_what_to_do():
    proc = run("perform", check=False, env={"SDL_VIDEODRIVER": "x11"})
    assert proc.returncode == 2
    assert "--headless" in proc.stderr and "Traceback" not in proc.stderr


def test_bad_coefficients_are_one_line(tmp_path):
    proc = run("render", "-o", str(tmp_path / "x.png"), "--capture", SYN, "--coeffs", "1,a", check=False)
    assert proc.returncode == 2 and "--coeffs" in proc.stderr and "Traceback" not in proc.stderr
