"""three.js, in headless Chromium, plays the exported ``.glb`` as the project's own reconstruction does.

Needs Node.js, Chromium (Debian's ``chromium``; ``FACEPUPPET_CHROMIUM`` names another) and three.js with
puppeteer-core (``npm install --prefix tools``); skipped where one is missing. ``tools/threejs_play.mjs`` serves
the file on 127.0.0.1 to a page that loads it with three.js's GLTFLoader, sets an AnimationMixer on its clip to
each sample time and reads back the morph influences, the world positions of some vertices (three.js blending
the targets) and the nodes' world matrices. The exporter writes one LINEAR sampler, so between keyframes three.js
must show the weights interpolated linearly between the two keys, which is what glTF specifies.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from puppet.export import export_take
from puppet.export.gltf import MorphFace, morph_face
from puppet.takes.take import Take

TOOLS = Path(__file__).resolve().parents[3] / "tools"
PLAYER = TOOLS / "threejs_play.mjs"
NPM_HINT = "npm install --prefix tools"
CHROMIUM_HINT = "apt-get install chromium, or set FACEPUPPET_CHROMIUM to a Chromium or Chrome"

FRAMES = (0, 13, 29)
"""Keyframes asked for (the first, one inside, the last), as in the Blender test."""

BETWEEN = (0.37, 6.5, 21.81, 28.25)
"""Times between keyframes asked for, in frames of the take (fractions of a frame after a key)."""

WEIGHT_TOL = 1e-5
"""How far three.js's influences may be from ours: weights are in [0, 1], so this is relative to their scale."""


def _player() -> tuple[list[str], dict[str, str]]:
    """The command that runs the three.js player and its environment, or skip where a part is missing."""
    node = shutil.which("node")
    if node is None:
        pytest.skip(f"Node.js is not installed (the three.js player runs on it): install it, then {NPM_HINT}")
    for module in ("three", "puppeteer-core"):
        if not (TOOLS / "node_modules" / module).is_dir():
            pytest.skip(f"the npm module {module} (for three.js in Chromium) is not installed: {NPM_HINT}")
    chromium = os.environ.get("FACEPUPPET_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
    if not Path(chromium).is_file():
        pytest.skip(f"Chromium is not installed at {chromium} (three.js runs in it): {CHROMIUM_HINT}")
    return [node, str(PLAYER)], {**os.environ, "FACEPUPPET_CHROMIUM": chromium}


def _play(glb: Path, times: list[float], vertices: np.ndarray) -> dict:
    """three.js's view of ``glb`` at ``times``: what ``tools/threejs_play.mjs`` prints."""
    command, env = _player()
    proc = subprocess.run(
        [*command, str(glb), "--vertices", ",".join(str(int(v)) for v in vertices), *(repr(t) for t in times)],
        capture_output=True,
        text=True,
        timeout=180,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout)


def _sample_times(take: Take) -> tuple[np.ndarray, list[float]]:
    """The file's key times (float32, as written) and the sample times: keys exactly, and times between keys."""
    keys = take.times.astype(np.float32)
    times = [float(keys[f]) for f in FRAMES] + [float(keys[0]) + b / take.rate for b in BETWEEN]
    return keys, times


def _weights_at(face: MorphFace, keys: np.ndarray, t: float) -> np.ndarray:
    """The take's weights at ``t`` as glTF's LINEAR sampler defines them, interpolated from our own keys."""
    k = keys.astype(np.float64)
    w = face.weights.astype(np.float64)
    return np.array([np.interp(t, k, w[:, j]) for j in range(w.shape[1])])


def _vertices(face: MorphFace) -> np.ndarray:
    """Vertices to compare: the 8 that move most over the take and 8 spread over the mesh."""
    moved = np.tensordot(face.weights.astype(np.float64), face.targets, axes=(1, 0))  # (N, V, 3)
    reach = np.linalg.norm(moved, axis=2).max(axis=0)
    spread = np.linspace(0, len(face.rest) - 1, 8).astype(np.int64)
    return np.unique(np.concatenate([np.argsort(reach)[-8:], spread]))


def _check(data: dict, take: Take, face: MorphFace, want: list[np.ndarray], vertices: np.ndarray) -> None:
    """three.js's clip, influences, vertex positions and node placement against the project's own values."""
    keys, times = _sample_times(take)
    clip = data["clip"]
    assert clip["count"] == 1 and clip["name"] == (take.slate or "take")
    # a glTF clip ends at its last key: the take's duration less its last frame's period
    assert clip["duration"] == pytest.approx(take.duration - 1.0 / take.rate, rel=1e-6)
    assert {t["name"] for t in clip["tracks"]} == {"face.morphTargetInfluences", "markers.morphTargetInfluences"}
    assert all(t["interpolation"] == "LINEAR" and t["keys"] == take.n_frames for t in clip["tracks"])

    meshes = {m["name"]: m for m in data["meshes"]}
    assert set(meshes) == {"face", "markers"}
    own = [_weights_at(face, keys, t) for t in times]
    # between keys the weights are far (in WEIGHT_TOL) from both keys around them: a held or nearest key fails
    for b, w in zip(BETWEEN, own[len(FRAMES) :], strict=True):
        f = int(b)
        assert min(np.abs(w - face.weights[f]).max(), np.abs(w - face.weights[f + 1]).max()) > 100 * WEIGHT_TOL
    for mesh in meshes.values():
        assert mesh["dictionary"] == {name: i for i, name in enumerate(face.names)}
        for t, got, w in zip(times, mesh["influences"], own, strict=True):
            err = np.abs(np.asarray(got) - w).max()
            assert err < WEIGHT_TOL, f"{mesh['name']} at {t:.4f} s: influences {err:.2e} from the take's weights"

    positions = np.asarray(meshes["face"]["positions"])  # (times, vertices, 3) metres, world space
    for i, t in enumerate(times):
        err = np.abs(positions[i] - face.surface(own[i])[vertices]).max()
        assert err < 1e-6, f"at {t:.4f} s: {err * 1e6:.3f} um from our blend of the same weights"
    for i, f in enumerate(FRAMES):
        err = np.abs(positions[i] - want[i][vertices]).max()
        assert err < 1e-4, f"frame {f}: {err * 1000:.4f} mm from the reconstruction"

    nodes = {n["name"]: n for n in data["nodes"]}
    for name in ("face", "markers"):  # the file places them at the origin, unscaled, every frame
        np.testing.assert_allclose(np.asarray(nodes[name]["matrixWorld"]), [np.eye(4).ravel()] * len(times))


def test_threejs_plays_a_rig_take_as_the_rig_reconstructs_it(tmp_path: Path) -> None:
    """A take on the shipped rig: three.js plays its ARKit-named shapes with the take's rig weights."""
    from puppet.face.rig import load_rig
    from puppet.live.stage import open_stage

    _player()  # skip before building anything
    stage = open_stage()
    model = stage.model
    take = Take(np.arange(30) / 30.0, stage.scores[200:230], metadata={"rate": 30.0, "model_sha256": model.hash()})
    glb = export_take(take, tmp_path / "head.glb", model, progress=False)
    face = morph_face(take, model)
    assert face.kind == "rig"
    rig = load_rig()
    want = [
        rig.geometry(model.rig_weights(take.coeffs[f].astype(np.float64))).astype(np.float64)[face.rig_vertices]
        * 0.01
        for f in FRAMES
    ]
    vertices = _vertices(face)
    _check(_play(glb, _sample_times(take)[1], vertices), take, face, want, vertices)


def test_threejs_plays_a_marker_take_as_the_model_reconstructs_it(tmp_path: Path) -> None:
    """A take of a marker model: three.js plays each component's + and - target with the take's weights."""
    from puppet.capture.formats import read_capture
    from puppet.face.fit import build_model
    from puppet.render.mesh import FaceMesh
    from puppet.resources import synthetic_capture_path

    _player()
    model, cleaned = build_model(read_capture(synthetic_capture_path()))
    scores = model.project(cleaned.capture.flat()[:30])
    take = Take(
        np.arange(30) / 30.0,
        scores,
        metadata={"rate": 30.0, "slate": "scene2 take1", "model_sha256": model.hash()},
    )
    glb = export_take(take, tmp_path / "markers.glb", model, levels=2, progress=False)
    face = morph_face(take, model, levels=2)
    assert face.kind == "components"
    surface = FaceMesh.from_model(model, levels=2)
    want = [surface.surface(take.coeffs[f].astype(np.float64)) * 0.001 for f in FRAMES]
    vertices = _vertices(face)
    _check(_play(glb, _sample_times(take)[1], vertices), take, face, want, vertices)
