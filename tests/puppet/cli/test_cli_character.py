"""``facepuppet perform --character`` and ``render --character``: the performer's avatar beside the captured face,
and the one-line errors and warning a user sees (run in-process through the CLI's ``main``)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from puppet.cli.main import main
from puppet.face.character import write_rig_character
from puppet.resources import synthetic_capture_path


@pytest.fixture(scope="module")
def avatar(tmp_path_factory):
    return write_rig_character(tmp_path_factory.mktemp("avatar") / "avatar.glb")


def _error(capsys, *argv: str) -> str:
    assert main(list(argv)) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("facepuppet: error: ") and "\n" not in err and "Traceback" not in err
    return err


def test_a_malformed_character_is_a_one_line_error_naming_it(capsys, tmp_path):
    bad = tmp_path / "avatar.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00 not really")
    err = _error(capsys, "perform", "--headless", "-o", str(tmp_path / "x.mp4"), "--character", str(bad))
    assert str(bad) in err and "glTF" in err
    err = _error(capsys, "render", "-o", str(tmp_path / "x.png"), "--character", str(tmp_path / "none.vrm"))
    assert "none.vrm: no such character file" in err


def test_a_character_with_no_arkit_target_is_a_one_line_error(capsys, tmp_path):
    path = write_rig_character(tmp_path / "plain.gltf")
    doc = json.loads(path.read_text())
    doc["meshes"][0]["extras"]["targetNames"] = [f"shape{i}" for i in range(7)]
    path.write_text(json.dumps(doc))
    err = _error(capsys, "render", "-o", str(tmp_path / "x.png"), "--character", str(path))
    assert str(path) in err and "ARKit" in err


def test_a_marker_capture_cannot_play_a_character(capsys, avatar, tmp_path):
    err = _error(
        capsys, "render", "-o", str(tmp_path / "x.png"), "--capture", str(synthetic_capture_path()),
        "--character", str(avatar),
    )  # fmt: skip
    assert "rig weights" in err and str(avatar) in err


def test_perform_headless_plays_the_character(egl, capsys, avatar, tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "perf.mp4"
    argv = ["perform", "--headless", "--seconds", "0.4", "--fps", "20", "--size", "320x240", "-o", str(out)]
    assert main([*argv, "--character", str(avatar)]) == 0
    err = capsys.readouterr().err
    warnings = [line for line in err.splitlines() if line.startswith("facepuppet: warning:")]
    assert len(warnings) == 1 and "46 of the 52 ARKit shapes" in warnings[0] and "TongueOut" in warnings[0]
    reader = imageio_ffmpeg.read_frames(str(out))
    assert next(reader)["size"] == (320, 240)
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(240, 320, 3).astype(int) for f in reader]
    assert len(frames) == 8
    right = [f[:, 165:] for f in frames]
    skin = ((right[0][..., 0] > right[0][..., 2] + 25) & (right[0][..., 0] > 120)).mean()
    assert skin > 0.1  # the character is drawn on the right
    assert max(np.abs(f - right[0]).mean() for f in right[1:]) > 0.2  # and it moves with the performance


def test_render_single_draws_the_character_alone(egl, capsys, avatar, tmp_path):
    out = tmp_path / "alone.png"
    assert main(["render", "--single", "--character", str(avatar), "--size", "240x240", "-o", str(out)]) == 0
    assert "JawOpen" in capsys.readouterr().out
    img = np.asarray(Image.open(out)).astype(int)
    assert img.shape == (240, 240, 3)
    skin = (img[..., 0] > img[..., 2] + 25) & (img[..., 0] > 120)
    assert skin.mean() > 0.15 and abs(np.nonzero(skin)[1].mean() - 120) < 30  # one head, in the middle
