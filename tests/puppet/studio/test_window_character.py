"""The studio with the performer's own character on the right (``perform --character``): drawn offscreen, its
mouth opens with the jaw component, its head turns with the capture's, and it is not edited here."""

from __future__ import annotations

import numpy as np
import pytest

SIZE = (640, 360)


@pytest.fixture(scope="module")
def stage(tmp_path_factory):
    from puppet.face.character import write_rig_character
    from puppet.live.stage import open_stage

    avatar = write_rig_character(tmp_path_factory.mktemp("avatar") / "avatar.glb")
    return open_stage(character=avatar)  # the embedded performance and its model, the avatar bound to it


@pytest.fixture(scope="module")
def win(egl, stage):
    from puppet.studio.window import StudioWindow

    # two frames of the same face, the head still, then turned by 0.35 rad of yaw
    scores = np.repeat(stage.scores[:1], 2, axis=0)
    head = np.array([[0.0, 0.0, 0.0], [0.35, 0.0, 0.0]])
    w = StudioWindow(
        stage.model, None, scores, stage.rate, size=SIZE, offscreen=True, clock=lambda: 0.0,
        head=head, character=stage.character,
    )  # fmt: skip
    yield w
    w.close()


def _view(img: np.ndarray, win, side: str) -> np.ndarray:
    r = win.layout.left_face if side == "left" else win.layout.right_face
    x, y, w, h = (int(v) for v in (r.x, r.y, r.w, r.h))
    return img[y : y + h, x : x + w].astype(int)


def _mouth_pixel(win) -> np.ndarray:
    """Where the character's mouth (the middle of the inner lips, at rest) is drawn in the window."""
    from puppet.face.rig import load_rig

    rig = load_rig()
    inner = rig.neutral[rig.landmark_vertices[60:68]].mean(axis=0) / 100.0 + [0.0, 1.6, 0.0]
    return win.cameras["right"].project(inner[None], win.viewport("right"), win.size[1])[0]


def test_the_character_takes_the_right_side_framed_on_its_own(win, stage):
    assert win.character is stage.character and win.right.mesh.is_mesh_face
    assert win.right.mesh.n_vertices == stage.character.n_vertices
    img = win.snapshot()
    right, left = _view(img, win, "right"), _view(img, win, "left")
    skin = lambda v: ((v[..., 0] > v[..., 2] + 25) & (v[..., 0] > 120)).mean()  # noqa: E731
    assert skin(right) > 0.15 and skin(left) > 0.15  # both heads, lit and skin-coloured, fill their views
    x, y = _mouth_pixel(win)
    r = win.layout.right_face
    assert r.x + 0.2 * r.w < x < r.x + 0.8 * r.w and r.y + 0.3 * r.h < y < r.y + 0.9 * r.h


def test_the_characters_mouth_opens_with_the_jaw_component(win):
    x, y = np.round(_mouth_pixel(win)).astype(int)
    patch = {}
    for value in (-1.0, 2.5):
        win.state.set_slider(0, value)  # PC1 is the jaw on the default model
        img = win.snapshot().astype(int)
        patch[value] = img[y - 4 : y + 10, x - 10 : x + 11]
    win.state.release()
    assert win.character.weights(np.eye(win.model.k)[0] * 2.5)[win.character.targets.index("JawOpen")] > 0.3
    closed, opened = patch[-1.0].mean(), patch[2.5].mean()
    assert opened < closed - 20  # the lips part on the dark mouth


def test_the_head_turns_with_the_captures_head_yaw(win):
    win.state.playback.seek(0)
    still = win.snapshot()
    win.state.playback.seek(1)
    turned = win.snapshot()
    above = slice(0, int(0.85 * win.layout.left_face.h))  # the timeline, which moves, runs along the views' foot
    np.testing.assert_array_equal(_view(still, win, "left")[above], _view(turned, win, "left")[above])
    a, b = _view(still, win, "right"), _view(turned, win, "right")
    assert np.abs(a - b).mean() > 3.0

    # the face swings towards +x: in this three-quarter view (from the subject's left) its features, the dark
    # eyes and mouth, move right in the image, as the nose does
    def features(v):
        dark = (v.max(axis=2) < 100) & (v[..., 0] > v[..., 2])  # dark and warm: not the bluish backdrop
        return np.nonzero(dark)[1].mean()

    nose = np.array([[0.0, 1.6 + 0.01, 0.13]])  # the nose tip, about
    pose = win.character.pose(0.35)
    moved = nose @ pose[:3, :3].T + pose[:3, 3]
    px = win.cameras["right"].project(np.vstack([nose, moved]), win.viewport("right"), win.size[1])
    assert px[1, 0] - px[0, 0] > 5 and features(b) - features(a) > 8
    win.state.reset_to_mean()
    assert win.right_pose() is None  # the mean face: the head at rest
    win.state.playback.seek(0)
    win.state.at_mean = False


def test_the_character_is_not_edited_here(win):
    import pygame

    win.handle(pygame.event.Event(pygame.KEYDOWN, key=pygame.K_e, mod=0, unicode="e", scancode=0))
    assert not win.edit_mode and "character" in win.message
    assert win.marker_pixels("right").shape == (0, 2)
    win.snapshot()
    assert win.right_coefficients().shape == (win.character.k,)
