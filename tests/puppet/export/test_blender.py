"""Blender imports the exported ``.glb`` and plays the same face as the project's own reconstruction.

Needs Blender as a Python module (``pip install -e ".[blender]"``: bpy, about 375 MB to download and 1 GB
installed, and it pins numpy below 2, so it is best kept in an environment of its own); skipped where bpy is not
installed. Blender runs in a subprocess: it imports the file with its glTF importer
(``bpy.ops.import_scene.gltf``), sets the scene to three frames of the take and reads back the evaluated mesh
(shape keys applied) and the shape-key values, which must be the take's weights: Blender clamps weights to each
key's slider range, [0, 1] (glTF-Blender-IO issue 1364), so the export keeps them there.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from puppet.export import export_take
from puppet.export.gltf import morph_face
from puppet.takes.take import Take

# a Python with bpy: this one, or the one FACEPUPPET_BLENDER_PYTHON names (scripts/test.sh makes .venv-blender,
# since bpy pins numpy below 2); the script Blender runs needs only bpy and numpy, not this project
BLENDER_PYTHON = os.environ.get("FACEPUPPET_BLENDER_PYTHON") or (
    sys.executable if importlib.util.find_spec("bpy") is not None else ""
)

pytestmark = pytest.mark.skipif(
    not BLENDER_PYTHON or not Path(BLENDER_PYTHON).exists(),
    reason="Blender (bpy) is not installed: pip install bpy, and set FACEPUPPET_BLENDER_PYTHON to that Python",
)

BLENDER_SCRIPT = r"""
import json, sys
import numpy as np
import bpy

glb, fps, frames, out = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3]), sys.argv[4]
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.fps, scene.render.fps_base = fps, 1.0
bpy.ops.import_scene.gltf(filepath=glb)
face = scene.objects["face"]
keys = face.data.shape_keys.key_blocks
names = [k.name for k in keys][1:]  # the first is the basis

def coords(mesh):
    co = np.empty(len(mesh.vertices) * 3)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3) @ np.array(face.matrix_world)[:3, :3].T + np.array(face.matrix_world)[:3, 3]
    return np.stack([co[:, 0], co[:, 2], -co[:, 1]], axis=1)  # Blender's +Z up back to glTF's +Y up

result = {"names": names, "rest": coords(face.data).tolist(), "frames": [], "values": [], "sliders": []}
for f in frames:
    scene.frame_set(f)
    evaluated = face.evaluated_get(bpy.context.evaluated_depsgraph_get())
    mesh = evaluated.to_mesh()
    result["frames"].append(coords(mesh).tolist())
    evaluated.to_mesh_clear()
    result["values"].append([k.value for k in keys][1:])
result["sliders"] = [[k.slider_min, k.slider_max] for k in keys][1:]
with open(out, "w") as fh:
    json.dump(result, fh)
"""

FRAMES = (0, 13, 29)
"""The take's frames Blender is asked for (at the take's rate a Blender frame is a take frame: frame = t * fps)."""


def _blender(glb: Path, rate: int, tmp_path: Path) -> dict:
    out = tmp_path / "blender.json"
    proc = subprocess.run(
        [BLENDER_PYTHON, "-c", BLENDER_SCRIPT, str(glb), str(rate), json.dumps(list(FRAMES)), str(out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return json.loads(out.read_text())


def _order(blender_rest: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """For each of our vertices, the Blender vertex it is: the same index where the importer kept the order (it
    does: the head has vertices that coincide at rest, so matching by position alone could swap them), else the
    one at its rest position."""
    from scipy.spatial import cKDTree

    if blender_rest.shape == rest.shape and np.abs(blender_rest - rest).max() < 1e-6:
        return np.arange(len(rest))
    dist, idx = cKDTree(blender_rest).query(rest)
    assert dist.max() < 1e-6
    return idx


def _check(data: dict, face, want: list[np.ndarray], tol_m: float = 1e-4) -> None:
    assert data["names"] == face.names
    rest = np.asarray(data["rest"])
    assert len(rest) == len(face.rest)
    idx = _order(rest, face.rest)
    for i, f in enumerate(FRAMES):
        values = np.asarray(data["values"][i])
        np.testing.assert_allclose(values, face.weights[f], atol=1e-6)  # nothing clamped
        got = np.asarray(data["frames"][i])[idx]
        err = np.abs(got - want[i]).max()
        assert err < tol_m, f"frame {f}: {err * 1000:.4f} mm from the reconstruction"
    assert all(lo == 0.0 and hi == 1.0 for lo, hi in data["sliders"])


def test_blender_plays_a_rig_take_as_the_rig_reconstructs_it(tmp_path):
    from puppet.face.rig import load_rig
    from puppet.live.stage import open_stage

    stage = open_stage()
    model = stage.model
    # a stretch with weights the PCA pushes below 0 (the export clips them, as the rig does)
    take = Take(np.arange(30) / 30.0, stage.scores[200:230], metadata={"rate": 30.0, "model_sha256": model.hash()})
    assert (model.rig_weights(take.coeffs.astype(np.float64), clip=False) < 0).any()
    glb = export_take(take, tmp_path / "head.glb", model, progress=False)
    face = morph_face(take, model)
    rig = load_rig()
    want = [
        rig.geometry(model.rig_weights(take.coeffs[f].astype(np.float64))).astype(np.float64)[face.rig_vertices]
        * 0.01
        for f in FRAMES
    ]
    _check(_blender(glb, 30, tmp_path), face, want)


def test_blender_plays_a_marker_take_as_the_model_reconstructs_it(tmp_path):
    from puppet.capture.formats import read_capture
    from puppet.face.fit import build_model
    from puppet.render.mesh import FaceMesh
    from puppet.resources import synthetic_capture_path

    model, cleaned = build_model(read_capture(synthetic_capture_path()))
    scores = model.project(cleaned.capture.flat()[:30])
    take = Take(np.arange(30) / 30.0, scores, metadata={"rate": 30.0, "model_sha256": model.hash()})
    assert take.coeffs.min() < 0 < take.coeffs.max()  # both halves of the components are used
    glb = export_take(take, tmp_path / "markers.glb", model, levels=2, progress=False)
    face = morph_face(take, model, levels=2)
    surface = FaceMesh.from_model(model, levels=2)
    want = [surface.surface(take.coeffs[f].astype(np.float64)) * 0.001 for f in FRAMES]
    _check(_blender(glb, 30, tmp_path), face, want)
