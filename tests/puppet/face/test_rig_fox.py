"""The fox made from the realistic head's model (:mod:`puppet.face.rig_fox`), the studio's default new face: it
plays from the model's coefficients, its muzzle is long, its ears stand above the skull, its nose is black and
its muzzle cream on orange fur, its long jaw opens about the hinge without tearing the mesh, and it renders.

``python -m tests.puppet.face.test_rig_fox`` redraws ``docs/fox.png`` (the fox from the front, the mouth a
little open) and ``docs/fox_jaw.png`` (from three-quarters, the jaw at +2.5 sigma), 640 x 480.
"""

from __future__ import annotations

import functools
import time
from pathlib import Path

import numpy as np
import pytest

from puppet.face.faces import default_new_face, faces_match
from puppet.face.model import FaceModel
from puppet.face.rig import load_rig
from puppet.face.rig_fox import HINGE_YZ, make_rig_fox

DOCS = Path(__file__).resolve().parents[3] / "docs"
SIZE = (640, 480)


@functools.lru_cache(maxsize=1)
def _stage():
    from puppet.live.stage import open_stage

    return open_stage()  # the real performance's model on the shipped head, and its new face


@pytest.fixture(scope="module")
def model() -> FaceModel:
    return _stage().model


@pytest.fixture(scope="module")
def fox(model) -> FaceModel:
    return make_rig_fox(model)


def _points(face: FaceModel, c: np.ndarray | None = None) -> np.ndarray:
    if c is None:
        return face.mean.reshape(-1, 3)
    return face.reconstruct(np.asarray(c, dtype=np.float64), dtype=np.float64).reshape(-1, 3)


def _jaw(model: FaceModel, sigma: float) -> np.ndarray:
    c = np.zeros(model.k)
    c[0] = sigma
    return c


def _edges() -> np.ndarray:
    tris = load_rig().triangles
    e = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0)


def _lengths(pts: np.ndarray, edges: np.ndarray) -> np.ndarray:
    return np.linalg.norm(pts[edges[:, 0]] - pts[edges[:, 1]], axis=1)


def _hsv(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) hue (degrees), saturation and value of sRGB uint8 colours."""
    x = np.asarray(rgb, dtype=np.float64) / 255.0
    hi, lo = x.max(axis=-1), x.min(axis=-1)
    d = np.maximum(hi - lo, 1e-9)
    r, g, b = x[..., 0], x[..., 1], x[..., 2]
    h = np.where(hi == r, ((g - b) / d) % 6.0, np.where(hi == g, (b - r) / d + 2.0, (r - g) / d + 4.0)) * 60.0
    return np.stack([h, (hi - lo) / np.maximum(hi, 1e-9), hi], axis=-1)


def test_the_fox_is_the_default_new_face_and_plays_from_the_models_coefficients(model, fox):
    assert model.has_rig
    start = time.perf_counter()
    again = make_rig_fox(model)
    assert time.perf_counter() - start < 2.0  # it is made whenever the studio opens (about 0.2 s)
    for a, b in ((fox.mean, again.mean), (fox.components, again.components), (fox.albedo, again.albedo)):
        assert np.array_equal(a, b)  # deterministic
    assert fox.k == model.k and np.array_equal(fox.stddev, model.stddev) and fox.dim == model.dim
    assert fox.metadata["kind"] == "mesh" and fox.metadata["name"] == "fox"
    assert fox.metadata["derived_from"]["model_sha256"] == model.hash()
    assert fox.metadata["rig"] == model.metadata["rig"]  # drawn with the rig's triangles and parts
    assert faces_match(fox, model)
    assert fox.albedo is not None and fox.albedo.shape == (model.dim // 3, 3) and fox.albedo.dtype == np.uint8
    assert np.array_equal(_stage().new_face.mean, fox.mean)  # what the studio opens with
    assert np.array_equal(default_new_face(model).components, fox.components)


def test_the_muzzle_is_long(model, fox):
    lm = load_rig().landmark_vertices
    corners = lm[[36, 39, 42, 45]]

    def length(p: np.ndarray) -> float:
        return float(p[lm[30], 2] - p[corners, 2].mean())  # nose tip ahead of the eye corners

    human, ours = _points(model), _points(fox)
    assert length(ours) >= 1.8 * length(human)
    # and narrow: the mouth is much narrower than the human's
    width = [abs(p[lm[54], 0] - p[lm[48], 0]) for p in (human, ours)]
    assert width[1] < 0.85 * width[0]


def test_the_ears_stand_above_the_skull(model, fox):
    a, b = model.metadata["rig"]["parts"]["head_and_neck"]
    human, ours = _points(model)[a : b + 1], _points(fox)[a : b + 1]
    skull = human[:, 1].max()
    for side in (1.0, -1.0):
        ear = ours[side * ours[:, 0] > 2.0]
        tip = ear[np.argmax(ear[:, 1])]
        assert tip[1] > skull + 2.0 and 3.0 < abs(tip[0]) < 10.0  # one on each side, well above the crown


def test_a_black_nose_a_cream_muzzle_and_orange_fur(model, fox):
    lm = load_rig().landmark_vertices
    markers = model.metadata["rig"]["markers"]
    value = _hsv(fox.albedo)
    nose = value[lm[30]]
    fur = value[[markers[n] for n in ("FOREHEAD_C", "FOREHEAD_L", "FOREHEAD_R", "TEMPLE_L", "TEMPLE_R")]]
    muzzle = value[[markers[n] for n in ("CHIN", "CHIN_UPPER", "CHEEK_LOW_L", "CHEEK_LOW_R")]]
    assert nose[2] < 0.25  # black
    assert np.all((fur[:, 0] < 35.0) & (fur[:, 1] > 0.6) & (fur[:, 2] > 0.6))  # orange-red
    assert np.all((muzzle[:, 1] < 0.25) & (muzzle[:, 2] > fur[:, 2].max()))  # cream, lighter than the fur


def test_the_long_jaw_opens_about_the_hinge(model, fox):
    names = model.rig_names
    assert int(np.argmax(model.rig_components[:, names.index("jawOpen")])) == 0  # PC1 opens the jaw
    lm = load_rig().landmark_vertices
    chin = lm[8]
    human_drop = _points(model)[chin, 1] - _points(model, _jaw(model, 2.5))[chin, 1]
    fox_drop = _points(fox)[chin, 1] - _points(fox, _jaw(model, 2.5))[chin, 1]
    assert human_drop > 1.0 and fox_drop > 1.15 * human_drop  # the longer jaw's tip travels further
    # the lower teeth turn about a lateral axis near the hinge: d = w x (p - h), w along x
    a, b = model.metadata["rig"]["parts"]["teeth"]
    d = (fox.components[0] * fox.stddev[0]).reshape(-1, 3)[a : b + 1]
    lower = np.linalg.norm(d, axis=1) > 0.5 * np.linalg.norm(d, axis=1).max()
    p, d = _points(fox)[a : b + 1][lower], d[lower]
    A = np.zeros((2 * len(p), 3))
    A[0::2, 0], A[0::2, 1], A[1::2, 0], A[1::2, 2] = -p[:, 2], 1.0, p[:, 1], 1.0
    rhs = np.ravel(np.c_[d[:, 1], d[:, 2]])
    (w, wz, wy), *_ = np.linalg.lstsq(A, rhs, rcond=None)
    hinge = np.array([-wy / w, wz / w])
    residual = np.linalg.norm(A @ np.array([w, wz, wy]) - rhs) / np.linalg.norm(rhs)
    assert w > 0.0 and residual < 0.25  # opening turns the jaw down (and back), and it is a turn
    assert np.linalg.norm(hinge - np.array(HINGE_YZ)) < 2.0
    # the teeth and the tongue stay inside the muzzle: behind the lips, below the nose, open or shut
    lips = lm[48:68]
    for c in (np.zeros(model.k), _jaw(model, 2.5)):
        pts = _points(fox, c)
        for part in ("teeth", "gums_and_tongue"):
            a, b = model.metadata["rig"]["parts"][part]
            inner = pts[a : b + 1]
            assert inner[:, 2].max() < pts[lips, 2].max() and inner[:, 1].max() < pts[lm[30], 1]


def test_the_mesh_never_tears(model, fox):
    edges = _edges()
    human0, fox0 = _lengths(_points(model), edges), _lengths(_points(fox), edges)
    moves = np.linalg.norm((model.components[0] * model.stddev[0]).reshape(-1, 3), axis=1) > 0.05
    moving = moves[edges[:, 0]] | moves[edges[:, 1]]
    assert (fox0 / human0)[moving].max() < 4.0  # the muzzle is the human's face stretched, never torn
    for sigma in np.linspace(0.5, 3.0, 6):
        human, ours = (_lengths(_points(f, _jaw(model, sigma)), edges) for f in (model, fox))
        # opening the jaw stretches no edge of the fox by more than 4 times what it stretches the human's
        # (the human's own edges shrink under the chin as the jaw opens, so lengths are compared to rest)
        assert ((ours / fox0) / (human / human0)).max() < 4.0, sigma


def test_it_renders_orange_beside_the_human(egl, model, fox):
    from puppet.render.offscreen import OffscreenStudio

    def bare(face: FaceModel) -> FaceModel:
        meta = {**face.metadata, "mesh": {"n_vertices": face.dim // 3, "faces": []}}
        return FaceModel(face.mean, face.components, face.stddev, face.explained_variance_ratio, meta)

    size = (640, 360)
    with OffscreenStudio(size, left=model, right=fox, samples=2) as s:
        img = s.render(np.zeros(model.k)).astype(int)
    with OffscreenStudio(size, left=bare(model), right=bare(fox), samples=2) as s:
        backdrop = s.render(np.zeros(model.k)).astype(int)
    half = slice(size[0] // 2 + 2, None)
    right, behind = img[:, half], backdrop[:, half]
    face = np.abs(right - behind).max(axis=2) > 12
    assert face.mean() > 0.3
    h, s, v = _hsv(right[face]).T
    orange = (h < 40.0) & (s > 0.45) & (v > 0.35)
    assert orange.mean() > 0.5  # mostly orange-red where the face is
    left = img[:, : size[0] // 2 - 2]
    skin = _hsv(left[np.abs(left - backdrop[:, : size[0] // 2 - 2]).max(axis=2) > 12])
    assert ((skin[:, 1] > 0.45) & (skin[:, 0] < 40.0)).mean() < 0.1  # the human keeps its skin


def write_docs(folder: Path = DOCS) -> list[Path]:
    """Draw the README's pictures of the fox: from the front, the mouth a little open; from three-quarters, the
    jaw open at +2.5 sigma."""
    from puppet.render.offscreen import OffscreenStudio

    model = _stage().model
    fox = make_rig_fox(model)
    pts = _points(fox)
    lo, hi = np.array([pts[:, 0].min(), -12.0, 0.0]), np.array([pts[:, 0].max(), pts[:, 1].max(), 20.0])
    with OffscreenStudio(SIZE, left=fox, samples=4) as s:
        cam = s.cameras[0]
        cam.yaw, cam.pitch = 6.0, 6.0
        cam.frame(lo, hi, SIZE[0] / SIZE[1], margin=1.02)  # the whole head, ears and all
        front = s.save_png(folder / "fox.png", _jaw(model, 0.8))
        cam.orbit(36.0, 2.0)
        side = s.save_png(folder / "fox_jaw.png", _jaw(model, 2.5))
    return [front, side]


if __name__ == "__main__":
    for path in write_docs():
        print(path)
