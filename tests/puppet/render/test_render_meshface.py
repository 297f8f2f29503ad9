"""A mesh face (a real mesh bound to the markers) draws its own vertices and triangles, and its mouth opens."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from puppet.face.meshbind import bind_markers, load_mesh, mesh_model
from puppet.face.model import FaceModel
from puppet.render.mesh import FaceMesh
from tests.shared_data import ICT, MEDIAPIPE, MEDIAPIPE_LANDMARKS, ict_landmarks


def _mesh_face(model: FaceModel, path: Path, landmarks) -> FaceModel:
    verts, faces = load_mesh(path)
    lm = landmarks(verts, faces) if callable(landmarks) else landmarks
    binding = bind_markers(verts, faces, model.mean.reshape(-1, 3), names=model.names, landmarks=lm)
    return mesh_model(model, binding)


def _change(model: FaceModel, face: FaceModel, moving: int, still: int) -> tuple[float, float]:
    """Mean pixel change around two vertices between the most closed and the most open frame of a take: the
    default capture's own performance, played through the model onto the mesh."""
    from puppet.live.stage import open_stage
    from puppet.render.offscreen import OffscreenStudio
    from puppet.resources import synthetic_capture_path

    take = open_stage(synthetic_capture_path()).scores
    assert take.shape[1] == face.k
    closed, opened = take[int(np.argmin(take[:, 0]))], take[int(np.argmax(take[:, 0]))]
    with OffscreenStudio((320, 320), left=face, samples=0) as studio:
        rest = studio.render(model.clamp(closed)).astype(int)
        moved = studio.render(model.clamp(opened)).astype(int)
        px = studio.cameras[0].project(studio.left.mesh.mean[[moving, still]], studio.viewports()[0])
    out = []
    for x, y in np.round(px).astype(int):
        assert 10 <= x < 310 and 10 <= y < 310
        out.append(float(np.abs(rest[y - 8 : y + 9, x - 8 : x + 9] - moved[y - 8 : y + 9, x - 8 : x + 9]).mean()))
    return out[0], out[1]


def test_mesh_face_uses_the_mesh_itself(model):
    markers = model.mean.reshape(-1, 3)
    rng = np.random.default_rng(1)
    verts = np.vstack([markers, markers[rng.integers(0, len(markers), 60)] + rng.normal(0, 4, (60, 3))])
    faces = np.array([[0, 1, 2], [1, 2, 3], [39, 40, 41]])
    corr = {n: i for i, n in enumerate(model.names)}
    face = mesh_model(model, bind_markers(verts, faces, markers, correspondence=corr, names=model.names))
    mesh = FaceMesh.from_model(face)
    assert mesh.is_mesh_face and mesh.n_vertices == len(verts) and mesh.n_wire == len(markers)
    np.testing.assert_array_equal(mesh.triangles, faces)
    np.testing.assert_allclose(mesh.mean, verts, atol=1e-9)  # already in the marker frame
    c = np.array([1.0, -0.5] + [0.0] * (face.k - 2))
    np.testing.assert_allclose(mesh.surface(c), face.reconstruct(c, dtype=np.float64).reshape(-1, 3), atol=1e-9)
    np.testing.assert_allclose(mesh.wire_basis()[-1], markers, atol=1e-6)


@pytest.mark.skipif(not MEDIAPIPE.is_file(), reason="MediaPipe canonical mesh not in ../shared/data/mesh")
def test_mediapipe_mesh_face_renders_and_opens_its_mouth(gl, model, tmp_path):
    face = _mesh_face(model, MEDIAPIPE, MEDIAPIPE_LANDMARKS)
    face.save(tmp_path / "face.npz")
    face = FaceModel.load(tmp_path / "face.npz")
    lip, forehead = _change(model, face, 14, 10)
    assert lip > 5.0 and lip > 10 * forehead


@pytest.mark.skipif(not ICT.is_file(), reason="ICT-FaceKit head not in ../shared/data/mesh")
def test_ict_head_renders_and_opens_its_mouth(gl, model):
    face = _mesh_face(model, ICT, ict_landmarks)
    bound = face.metadata["mesh"]["bound"]
    lower = bound[model.names.index("LIP_LOWER_C")]
    verts = face.mean.reshape(-1, 3)
    top = int(np.argmax(verts[:, 1]))  # the crown: rigid
    lip, crown = _change(model, face, lower, top)
    assert lip > 5.0 and lip > 10 * crown
