"""The face on the GPU: the blend equals the model, component 1 moves the mouth, both faces are drawn."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from puppet.face.model import FaceModel

SIZE = (480, 360)


@pytest.fixture(scope="module")
def studio(gl, model):
    """A single-face offscreen studio on the default model (skips when no GL context can be made)."""
    from puppet.render.offscreen import OffscreenStudio

    s = OffscreenStudio(SIZE, left=model, levels=3, samples=4)
    yield s
    s.release()


@pytest.fixture(scope="module")
def pair(gl, model):
    """Two faces side by side: the model and a copy with its components zeroed (the mean face, always)."""
    from puppet.render.offscreen import OffscreenStudio

    still = FaceModel(
        model.mean, 0 * model.components, model.stddev, model.explained_variance_ratio, model.metadata
    )
    s = OffscreenStudio((640, 360), left=model, right=still, levels=2, samples=4)
    yield s
    s.release()


def test_gpu_reconstruction_equals_the_model(studio, model):
    rng = np.random.default_rng(7)
    renderer = studio.left
    for c in rng.uniform(-3, 3, size=(6, model.k)):
        gpu = renderer.gpu_reconstruct(c)
        np.testing.assert_allclose(gpu, model.reconstruct(c, dtype=np.float64).reshape(-1, 3), atol=1e-4)
        np.testing.assert_allclose(gpu, model.reconstruct(c).reshape(-1, 3), atol=1e-4)


def test_zero_coefficients_give_the_mean(studio, pair, model):
    np.testing.assert_allclose(
        studio.left.gpu_reconstruct(np.zeros(model.k)), model.mean.reshape(-1, 3), atol=1e-4
    )
    # and render as the mean: both halves of the pair (model at c = 0, zeroed model at anything) are identical
    img = pair.render(np.zeros(model.k)).astype(int)
    half = img.shape[1] // 2
    diff = np.abs(img[:, 2 : half - 2] - img[:, half + 2 : 2 * half - 2])  # all but the divider
    assert diff.max() <= 2 and np.mean(diff > 0) < 1e-3  # the same up to sub-pixel rounding of the offset


def test_gpu_surface_equals_the_subdivided_model(studio, model):
    c = np.random.default_rng(3).uniform(-2.5, 2.5, model.k)
    mesh = studio.left.mesh
    pos, normals = studio.left.gpu_surface(c)
    np.testing.assert_allclose(pos, mesh.surface(c), atol=1e-3)
    ref = np.cross(mesh.G_u @ mesh.surface(c), mesh.G_v @ mesh.surface(c))
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    assert np.min(np.sum(normals * ref, axis=1)) > 0.9999


def _windows(studio, points: np.ndarray, half: int = 7) -> list[tuple[slice, slice]]:
    """Pixel windows around the projected points in the first viewport."""
    px = studio.cameras[0].project(points, studio.viewports()[0], studio.size[1])
    out = []
    for col, row in np.round(px).astype(int):
        out.append((slice(max(row - half, 0), row + half + 1), slice(max(col - half, 0), col + half + 1)))
    return out


def test_component_one_moves_the_mouth_not_the_forehead(studio, model):
    mesh = studio.left.mesh
    rest = np.zeros(model.k)
    open_jaw = rest.copy()
    open_jaw[0] = 3.0
    a = studio.render(rest).astype(np.int16)
    b = studio.render(open_jaw).astype(np.int16)
    mouth = mesh.mean[np.r_[mesh.region("lower_lip"), mesh.region("jaw")]]
    forehead = mesh.mean[mesh.region("forehead")]
    assert len(mouth) >= 6 and len(forehead) >= 5
    diff = np.abs(a - b).sum(axis=2)  # 0..765 per pixel
    mouth_change = np.mean([diff[w].mean() for w in _windows(studio, mouth)])
    forehead_change = max(diff[w].mean() for w in _windows(studio, forehead))
    assert mouth_change > 60.0
    assert forehead_change < 5.0  # at most a sub-pixel shimmer where the outline meets the background


def test_both_faces_are_drawn_side_by_side(pair, model):
    img = pair.render(np.zeros(model.k), mode="surface").astype(int)
    h, w, _ = img.shape
    skin = (img[..., 0] > img[..., 2] + 40) & (img[..., 0] > 120)  # warm skin against the cool grey background
    for half in (skin[:, : w // 2], skin[:, w // 2 :]):
        assert half.mean() > 0.15
        rows, cols = np.nonzero(half)
        # centred in its half
        assert abs(cols.mean() - half.shape[1] / 2) < 0.08 * half.shape[1]
        assert abs(rows.mean() - h / 2) < 0.12 * h


def test_wire_mode_and_marker_overlay(studio, model):
    c = np.zeros(model.k)
    wire = studio.render(c, mode="wire").astype(int)
    surf = studio.render(c, mode="surface").astype(int)
    over = studio.render(c, mode="surface", markers=True).astype(int)
    assert not np.array_equal(surf, over)
    # the wireframe has no skin, but bright lines and dots at the projected markers
    skin = (wire[..., 0] > wire[..., 2] + 40) & (wire[..., 0] > 120)
    assert skin.mean() < 0.01
    brightness = wire.sum(axis=2)
    windows = _windows(studio, studio.left.mesh.mean, half=2)
    assert np.mean([brightness[w].max() > 450 for w in windows]) > 0.9
    with pytest.raises(ValueError, match="draw mode"):
        studio.render(c, mode="solid")


def test_rendering_is_deterministic(studio, model):
    c = np.linspace(-1.5, 1.5, model.k)
    assert np.array_equal(studio.render(c), studio.render(c))
    studio.render(-c, mode="wire")
    assert np.array_equal(studio.render(c), studio.render(c))


def test_update_face_reuploads_the_basis(gl, model):
    from puppet.render.offscreen import OffscreenStudio

    edited = copy.deepcopy(model)
    edited.components[0] *= -1.0
    edited._bases.clear()
    with OffscreenStudio((160, 120), left=model, levels=1, samples=0) as s:
        c = np.zeros(model.k)
        c[0] = 2.0
        s.left.update_face(edited)
        np.testing.assert_allclose(s.left.gpu_reconstruct(c), edited.markers(c), atol=1e-4)
        pos, _ = s.left.gpu_surface(c)
        np.testing.assert_allclose(pos, s.left.mesh.surface(c), atol=1e-3)


def test_camera_orbit_zoom_reset_and_projection():
    from puppet.render.camera import Camera

    cam = Camera.framing([-60, -80, 50], [60, 80, 120], aspect=1.0, yaw=0.0, pitch=0.0)
    home = cam.view().copy()
    centre = cam.project(cam.target[None], (0, 0, 200, 100))[0]
    np.testing.assert_allclose(centre, [100, 50], atol=1e-9)
    corners = cam.project(np.array([[-60, -80, 120], [60, 80, 120]]), (0, 0, 100, 100))
    assert np.all((corners > 0) & (corners < 100))  # the box fits
    cam.orbit(30, 10)
    cam.zoom(0.5)
    assert cam.yaw == 30 and cam.pitch == 10
    assert not np.allclose(cam.view(), home)
    np.testing.assert_allclose(np.linalg.norm(cam.eye - cam.target), cam.distance)
    cam.orbit(0, 200)
    assert cam.pitch == 85
    cam.reset()
    np.testing.assert_allclose(cam.view(), home)
    P = cam.projection(1.5)
    assert P[0, 0] == pytest.approx(P[1, 1] / 1.5)


def test_a_face_with_no_known_layout_draws_its_markers(gl):
    from puppet.render.offscreen import OffscreenStudio

    rng = np.random.default_rng(5)
    m = 12
    names = [f"P{i}" for i in range(m)]
    X = np.r_[rng.uniform(-50, 50, (m, 2)).T, np.full((1, m), 90.0)].T.ravel() + rng.normal(0, 2, (200, 3 * m))
    links = [[names[i], names[i + 1]] for i in range(m - 1)]
    odd = FaceModel.fit(X, k=3, metadata={"names": names, "links": links})
    with OffscreenStudio((160, 120), left=odd, levels=2, samples=0) as s:
        assert len(s.left.mesh.triangles) == 0 and len(s.left.mesh.links) == m - 1
        c = np.array([1.0, -1.0, 0.5])
        np.testing.assert_allclose(s.left.gpu_reconstruct(c), odd.markers(c), atol=1e-4)
        for mode in ("surface", "wire"):  # no surface to draw: both show the markers
            img = s.render(c, mode=mode).astype(int)
            assert (img.sum(axis=2) > 450).sum() > 20
