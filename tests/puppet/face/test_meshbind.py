"""Binding a mesh to the markers: exact at bound vertices, smooth between, rigid far away; real meshes open
their mouths with the captured jaw component."""

from __future__ import annotations

import numpy as np
import pytest

from puppet.capture.formats import read_capture
from puppet.capture.layout import DEFAULT_LAYOUT
from puppet.face.fit import build_model
from puppet.face.meshbind import bind_markers, load_mesh, mesh_model, similarity_from_pairs
from puppet.face.model import FaceModel
from puppet.resources import synthetic_capture_path
from tests.shared_data import ICT, MEDIAPIPE, MEDIAPIPE_LANDMARKS, ict_landmarks


@pytest.fixture(scope="module")
def model() -> FaceModel:
    return build_model(read_capture(synthetic_capture_path()))[0]


def _sphere(n: int = 2000) -> tuple[np.ndarray, np.ndarray]:
    """A head-sized point sphere (Fibonacci), radius 110 mm, as a triangle-free vertex set plus a dummy face."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5**0.5) * i
    pts = 110.0 * np.c_[np.cos(theta) * np.sin(phi), np.cos(phi), np.sin(theta) * np.sin(phi)]
    return pts, np.zeros((0, 3), dtype=np.int64)


@pytest.fixture(scope="module")
def synthetic():
    """The default layout's markers plus a sphere of vertices around them, bound by correspondence."""
    markers = np.asarray(DEFAULT_LAYOUT.neutral)
    sphere, faces = _sphere()
    verts = np.vstack([markers, sphere])
    corr = {n: i for i, n in enumerate(DEFAULT_LAYOUT.names)}
    binding = bind_markers(verts, faces, markers, correspondence=corr, names=DEFAULT_LAYOUT.names)
    return binding


def test_reproduces_marker_displacements_at_bound_vertices(synthetic, model):
    d = (model.components[0] * model.stddev[0] * 2).reshape(-1, 3)
    out = synthetic.displace(d)
    np.testing.assert_allclose(out[synthetic.bound], d, atol=1e-6)
    np.testing.assert_allclose(synthetic.frame, np.eye(3), atol=1e-9)


def test_smooth_and_bounded_elsewhere(synthetic, model):
    for c in range(model.k):
        d = (model.components[c] * model.stddev[c] * 2).reshape(-1, 3)
        out = synthetic.displace(d)
        assert np.linalg.norm(out, axis=1).max() <= 1.5 * np.linalg.norm(d, axis=1).max()


def test_far_vertices_stay_rigid(synthetic):
    rng = np.random.default_rng(0)
    d = rng.normal(size=(39, 3))
    out = synthetic.displace(d)
    back = synthetic.vertices[:, 2] < -40.0  # the back of the head, far from every marker
    assert back.sum() > 500
    assert np.abs(out[back]).max() < 1e-6
    assert np.all(synthetic.falloff[back] == 0.0)


def test_translation_and_affine_fields_are_reproduced(synthetic):
    full = synthetic.falloff == 1.0
    assert full.sum() > 39
    t = np.array([1.0, -2.0, 0.5])
    out = synthetic.displace(np.tile(t, (39, 1)))
    np.testing.assert_allclose(out[full], np.tile(t, (full.sum(), 1)), atol=1e-6)
    a = np.array([[0.01, 0.02, 0.0], [0.0, -0.01, 0.03], [0.02, 0.0, 0.01]])
    markers = synthetic.vertices[synthetic.bound]
    out = synthetic.displace(markers @ a.T)
    np.testing.assert_allclose(out[full], synthetic.vertices[full] @ a.T, atol=1e-6)
    # in the falloff zone the field is the affine field scaled down, never more
    zone = (synthetic.falloff > 0) & (synthetic.falloff < 1)
    np.testing.assert_allclose(
        synthetic.displace(np.tile(t, (39, 1)))[zone], synthetic.falloff[zone, None] * t, atol=1e-6
    )


def test_landmark_alignment_finds_the_marker_vertices():
    """A mesh that is the markers (and a sphere) moved by a similarity is bound back to the marker vertices."""
    markers = np.asarray(DEFAULT_LAYOUT.neutral)
    sphere, _ = _sphere(500)
    verts = np.vstack([markers, sphere])
    c, s = np.cos(0.4), np.sin(0.4)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    mesh = verts @ rot.T * 0.1 + np.array([3.0, 1.0, -2.0])  # cm, turned, moved
    names = DEFAULT_LAYOUT.names
    lm = {n: names.index(n) for n in ("NOSE_TIP", "CHIN", "MOUTH_CORNER_L", "MOUTH_CORNER_R", "FOREHEAD_C")}
    scale, r, _ = similarity_from_pairs({n: mesh[i] for n, i in lm.items()}, markers, names)
    assert scale == pytest.approx(10.0)
    np.testing.assert_allclose(r, rot.T, atol=1e-9)
    binding = bind_markers(mesh, np.zeros((0, 3), dtype=np.int64), markers, names=names, landmarks=lm)
    np.testing.assert_array_equal(binding.bound, np.arange(39))
    d = np.zeros((39, 3))
    d[names.index("CHIN"), 1] = -5.0  # 5 mm down in the marker frame
    out = binding.displace(d)
    np.testing.assert_allclose(out[names.index("CHIN")], rot @ np.array([0, -0.5, 0]), atol=1e-9)


def test_mesh_model_blends_like_the_markers(synthetic, model):
    mm = mesh_model(model, synthetic)
    assert mm.dim == 3 * len(synthetic.vertices) and mm.k == model.k
    c = np.array([1.5, -0.5] + [0.0] * (model.k - 2))
    face = mm.reconstruct(c, dtype=np.float64).reshape(-1, 3)
    marks = model.markers(c)
    np.testing.assert_allclose(
        face[synthetic.bound] - synthetic.vertices[synthetic.bound], marks - model.mean.reshape(-1, 3), atol=1e-6
    )
    assert mm.metadata["kind"] == "mesh"


def test_errors():
    markers = np.asarray(DEFAULT_LAYOUT.neutral)
    with pytest.raises(ValueError, match="correspondence or landmark"):
        bind_markers(markers, np.zeros((0, 3), dtype=np.int64), markers, names=DEFAULT_LAYOUT.names)
    with pytest.raises(ValueError, match="lacks"):
        bind_markers(markers, np.zeros((0, 3), dtype=np.int64), markers, {"CHIN": 0}, DEFAULT_LAYOUT.names)
    with pytest.raises(FileNotFoundError):
        load_mesh("no-such-mesh.obj")


def _mouth_opens(model: FaceModel, verts, faces, landmarks, upper, lower):
    binding = bind_markers(verts, faces, model.mean.reshape(-1, 3), names=model.names, landmarks=landmarks)
    mm = mesh_model(model, binding)
    c = np.zeros(model.k)
    c[0] = 2.0
    moved = mm.reconstruct(c, dtype=np.float64).reshape(-1, 3) - verts
    # the mesh's own down: the marker frame's -y carried to the mesh frame
    down = np.array([0.0, -1.0, 0.0]) @ binding.frame
    down /= np.linalg.norm(down)
    return binding, moved, float(moved[lower] @ down), float(moved[upper] @ down)


@pytest.mark.skipif(not MEDIAPIPE.is_file(), reason="MediaPipe canonical mesh not in ../shared/data/mesh")
def test_mediapipe_mouth_opens(model):
    verts, faces = load_mesh(MEDIAPIPE)
    assert verts.shape == (468, 3)
    binding, moved, low, up = _mouth_opens(model, verts, faces, MEDIAPIPE_LANDMARKS, 13, 14)
    assert low > up + 0.05  # cm: the inner lower lip goes down more than the inner upper lip
    assert low > 0.1
    assert np.all(np.isfinite(moved))


@pytest.mark.skipif(not ICT.is_file(), reason="ICT-FaceKit head not in ../shared/data/mesh")
def test_ict_head_mouth_opens(model):
    verts, faces = load_mesh(ICT)
    assert verts.shape == (26719, 3)
    names = model.names
    lm = ict_landmarks(verts, faces)
    binding = bind_markers(verts, faces, model.mean.reshape(-1, 3), names=names, landmarks=lm)
    upper = binding.bound[names.index("LIP_UPPER_C")]
    lower = binding.bound[names.index("LIP_LOWER_C")]
    binding, moved, low, up = _mouth_opens(model, verts, faces, lm, upper, lower)
    assert low > up + 0.05
    assert low > 0.1
    # the back of the head stays still
    back = verts[:, 2] < 0.0
    assert np.abs(moved[back]).max() < 1e-6
