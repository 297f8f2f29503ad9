"""``facepuppet retarget``: onto a capture's neutral frame, and onto a mesh bound by a correspondence file."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from puppet.capture.capture import Capture
from puppet.capture.formats import read_capture, write_capture
from puppet.face.model import FaceModel
from puppet.resources import synthetic_capture_path


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "puppet.cli", *args],
        capture_output=True,
        text=True,
        env={"COLUMNS": "200", "PATH": ""},
    )


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    from puppet.face.fit import build_model

    path = tmp_path_factory.mktemp("model") / "model.npz"
    build_model(read_capture(synthetic_capture_path()))[0].save(path)
    return path


def _write_obj(path, verts: np.ndarray, faces: np.ndarray) -> None:
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts] + [
        f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces
    ]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def test_retarget_onto_a_mesh_by_correspondence(tmp_path, model_file):
    model = FaceModel.load(model_file)
    markers = model.mean.reshape(-1, 3) / 10.0  # the mesh in cm
    rng = np.random.default_rng(3)
    extra = markers[rng.integers(0, len(markers), 80)] + rng.normal(0, 0.4, (80, 3))
    verts = np.vstack([extra[:40], markers, extra[40:]])
    faces = np.array([[i, i + 1, i + 2] for i in range(0, len(verts) - 2, 3)])
    _write_obj(tmp_path / "head.obj", verts, faces)
    corr = {n: 40 + i for i, n in enumerate(model.names)}
    (tmp_path / "corr.json").write_text(json.dumps(corr), encoding="utf-8")
    out = tmp_path / "face.npz"
    proc = run(
        "retarget", "--model", str(model_file), "--target", str(tmp_path / "head.obj"),
        "--correspondence", str(tmp_path / "corr.json"), "-o", str(out),
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert f"{len(verts)} vertices" in proc.stdout and "39 bound markers" in proc.stdout
    assert "rigid vertices" in proc.stdout
    face = FaceModel.load(out)
    assert face.metadata["kind"] == "mesh" and face.k == model.k
    np.testing.assert_allclose(face.mean.reshape(-1, 3), verts, atol=1e-5)
    np.testing.assert_array_equal(np.asarray(face.metadata["mesh"]["faces"]), faces)
    c = np.zeros(model.k)
    c[0] = 2.0
    moved = face.reconstruct(c, dtype=np.float64).reshape(-1, 3)[40:79] - verts[40:79]
    np.testing.assert_allclose(moved, (model.markers(c) - model.mean.reshape(-1, 3)) / 10.0, atol=1e-5)
    # without a correspondence or landmarks: one line saying how to write one
    proc = run("retarget", "--model", str(model_file), "--target", str(tmp_path / "head.obj"), "-o", str(out))
    assert proc.returncode == 2
    assert "--correspondence" in proc.stderr and "--landmarks" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_retarget_onto_a_capture_neutral(tmp_path, model_file):
    model = FaceModel.load(model_file)
    cap = read_capture(synthetic_capture_path())
    scaled = Capture(cap.frames[:3][:, ::-1] * 1.2, cap.names[::-1], cap.rate)  # reordered: matched by name
    write_capture(scaled, tmp_path / "big.trc")
    out = tmp_path / "big.npz"
    proc = run("retarget", "--model", str(model_file), "--target", str(tmp_path / "big.trc"), "-o", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "39 markers" in proc.stdout
    face = FaceModel.load(out)
    where = {n: i for i, n in enumerate(cap.names)}
    expected = cap.frames[0][[where[n] for n in model.names]] * 1.2
    np.testing.assert_allclose(face.mean.reshape(-1, 3), expected, atol=1e-3)
    assert face.k == model.k and face.names == model.names
    proc = run("retarget", "--target", str(tmp_path / "big.trc"), "--frame", "9", "-o", str(out))
    assert proc.returncode == 2 and "--frame 9" in proc.stderr


def test_the_readme_example_on_the_shipped_mesh_opens_its_mouth(model_file, tmp_path):
    # the README's worked example: MediaPipe's canonical face ships with a landmarks file, both named without paths
    out = tmp_path / "mp_face.npz"
    proc = run("retarget", "--model", str(model_file), "--target", "mediapipe_face",
               "--landmarks", "mediapipe_face_landmarks", "-o", str(out))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "468 vertices" in proc.stdout and "39 bound markers" in proc.stdout
    face = FaceModel.load(out)
    # +PC1 opens the jaw on the marker face: on the mesh the lower lip (14) drops away from the upper (13)
    v0 = face.reconstruct(np.zeros(face.k)).reshape(-1, 3)
    c = np.zeros(face.k)
    c[0] = 2.0
    v1 = face.reconstruct(c).reshape(-1, 3)
    gap0, gap1 = v0[13, 1] - v0[14, 1], v1[13, 1] - v1[14, 1]
    assert gap1 - gap0 > 0.1, (gap0, gap1)  # mesh units (cm): over a millimetre at 2 sigma (1.7 measured)
