"""A character (a glTF avatar in weight space) on the GPU: blended exactly, framed by its head, drawn in its own
colours, and turned by a pose."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def character(tmp_path_factory):
    from puppet.face.character import load_character, write_rig_character

    return load_character(write_rig_character(tmp_path_factory.mktemp("avatar") / "avatar.glb"))


def test_the_gpu_blends_the_targets_weights_exactly(gl, character):
    from puppet.render.gl import FaceRenderer
    from puppet.render.offscreen import create_context

    ctx = create_context()
    try:
        w = np.array([0.0, 1.0, 0.8, 0.2, 0.0, 0.5], dtype=np.float32)
        want = character.face.reconstruct(w, dtype=np.float64).reshape(-1, 3)
        for cpu in (False, True):  # the blend pass (a GPU's) and the numpy blend (software GL's)
            r = FaceRenderer(ctx, character.face, cpu_blend=cpu)
            if not cpu:
                pos, normals = r.gpu_surface(w)
                np.testing.assert_allclose(pos, want, atol=1e-5)
                assert np.isfinite(normals).all()
            lo, hi = r.mesh.bounds()  # the head's box from the file, not every vertex
            np.testing.assert_allclose(np.r_[lo, hi], np.ravel(character.face.metadata["mesh"]["frame_box"]))
            r.release()
    finally:
        ctx.release()


def test_the_character_wears_its_colours_and_turns_with_a_pose(gl, character):
    from puppet.render.offscreen import OffscreenStudio

    with OffscreenStudio((200, 200), left=character.face, samples=0) as studio:
        rest = studio.render(np.zeros(character.k)).astype(int)
        same = studio.render(np.zeros(character.k), poses=[np.eye(4)]).astype(int)
        turned = studio.render(np.zeros(character.k), poses=[character.pose(0.5)]).astype(int)
    np.testing.assert_array_equal(rest, same)
    assert np.abs(turned - rest).mean() > 3.0
    skin = (rest[..., 0] > rest[..., 2] + 25) & (rest[..., 0] > 120)
    dark = (rest.max(axis=2) < 110) & (rest[..., 0] > rest[..., 2] + 3)  # dark and warm: not the bluish backdrop
    cols = np.nonzero(dark)[1]
    assert skin.mean() > 0.2 and 5 < dark.sum() < 2000 and 60 < cols.min() <= cols.max() < 140  # eyes, mouth
