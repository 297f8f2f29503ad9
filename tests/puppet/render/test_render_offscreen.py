"""Offscreen stills and videos: PNG files, H.264 MP4s with the right frames and duration, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from puppet.export.video import render_video


@pytest.fixture(scope="module")
def small(gl, model):
    """A small side-by-side studio (odd width, to exercise the padding for H.264)."""
    from puppet.render.offscreen import OffscreenStudio

    s = OffscreenStudio((241, 120), left=model, right=model, levels=1, samples=2)
    yield s
    s.release()


def test_render_is_an_image(small, model):
    img = small.render(np.zeros(model.k))
    assert img.shape == (120, 241, 3) and img.dtype == np.uint8
    # the image is upright: the forehead (top of the face) is nearer the first row than the chin
    mesh = small.left.mesh
    cam, vp = small.cameras[0], small.viewports()[0]
    top, bottom = cam.project(mesh.mean[mesh.indices(["FOREHEAD_C", "CHIN"])], vp, 120)[:, 1]
    assert top < bottom
    skin = img[..., 0].astype(int) > img[..., 2].astype(int) + 40
    rows = np.nonzero(skin[:, :120].any(axis=1))[0]
    assert rows.min() <= top + 3 and rows.max() >= bottom - 12


def test_save_png(small, model, tmp_path):
    from PIL import Image

    path = small.save_png(tmp_path / "face.png", np.ones(model.k), mode="wire")
    with Image.open(path) as im:
        assert im.size == (241, 120) and im.mode == "RGB"
        assert np.array_equal(np.asarray(im), small.render(np.ones(model.k), mode="wire"))


def test_render_video_frames_and_duration(small, model, tmp_path):
    import imageio_ffmpeg

    n, fps = 12, 24.0
    t = np.linspace(0, 1, n)
    frames = np.zeros((n, model.k))
    frames[:, 0] = 3 * np.sin(2 * np.pi * t)
    path = render_video(small, tmp_path / "take.mp4", frames, fps=fps, progress=False)
    assert path.stat().st_size > 1000
    count, secs = imageio_ffmpeg.count_frames_and_secs(str(path))
    assert count == n
    assert secs == pytest.approx(n / fps, abs=0.05)
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    assert tuple(meta["size"]) == (242, 120)  # padded to an even width for 4:2:0
    assert meta["fps"] == pytest.approx(fps)
    first = np.frombuffer(next(reader), dtype=np.uint8).reshape(120, 242, 3)
    reader.close()
    expected = small.render(frames[0]).astype(int)
    assert np.abs(first[:, :241].astype(int) - expected).mean() < 6  # lossy, but the same picture


def test_render_video_rejects_bad_input(small, model, tmp_path):
    with pytest.raises(ValueError, match="fps"):
        render_video(small, tmp_path / "x.mp4", np.zeros((2, model.k)), fps=0, progress=False)
    with pytest.raises(ValueError, match="no frames"):
        render_video(small, tmp_path / "x.mp4", np.zeros((0, model.k)), progress=False)


def test_context_error_names_the_egl_packages(monkeypatch):
    import moderngl

    from puppet.render import offscreen

    def fail(**kwargs):
        raise Exception("no display")

    monkeypatch.setattr(moderngl, "create_standalone_context", fail)
    with pytest.raises(offscreen.RenderError, match="libegl1 libegl-mesa0 libgl1-mesa-dri"):
        offscreen.create_context()
