"""Exports in the formats other tools read: Live Link Face CSV (Unreal, MotionBuilder), a glTF binary every importer
plays the same (weights in [0, 1], ARKit-named rig shapes, split components), and an MP4 with its index first."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from puppet.capture.arkit import ARKIT_NAMES, arkit_from_rig, rig_targets
from puppet.cli.main import main as cli_main
from puppet.export import export_take
from puppet.export.gltf import morph_face, shipped_rig_of, split_coefficients
from puppet.takes.journal import write_take
from puppet.takes.take import Take

TOOLS = Path(__file__).resolve().parents[3] / "tools"


@pytest.fixture(scope="module")
def stage():
    from puppet.live.stage import open_stage

    return open_stage()


@pytest.fixture(scope="module")
def rig_model(stage):
    return stage.model


@pytest.fixture(scope="module")
def marker_model():
    from puppet.capture.formats import read_capture
    from puppet.face.fit import build_model
    from puppet.resources import synthetic_capture_path

    fitted, _ = build_model(read_capture(synthetic_capture_path()))
    return fitted


@pytest.fixture(scope="module")
def saved(rig_model, marker_model, tmp_path_factory):
    """The two models saved, for ``--model``."""
    folder = tmp_path_factory.mktemp("models")
    rig_model.save(folder / "rig.npz")
    marker_model.save(folder / "markers.npz")
    return {"rig": folder / "rig.npz", "markers": folder / "markers.npz"}


def rig_take(stage, rate: float, seconds: float, start: int = 100) -> Take:
    """A take of the real performance's coefficients at ``rate`` (its frames taken one after another)."""
    n = int(round(rate * seconds))
    model = stage.model
    return Take(
        np.arange(n) / rate,
        stage.scores[start : start + n],
        metadata={"rate": rate, "model_sha256": model.hash(), "slate": "s1_sh1_t001"},
    )


def _glb_arrays(path: Path):
    """The document, and a function from an accessor index to its array."""
    import pygltflib as g

    gltf = g.GLTF2().load(str(path))
    blob = gltf.binary_blob()

    def arr(index: int) -> np.ndarray:
        acc = gltf.accessors[index]
        view = gltf.bufferViews[acc.bufferView]
        dtype = {g.FLOAT: np.float32, g.UNSIGNED_SHORT: np.uint16, g.UNSIGNED_INT: np.uint32}[acc.componentType]
        width = {"SCALAR": 1, "VEC3": 3}[acc.type]
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        a = np.frombuffer(blob, dtype=dtype, count=acc.count * width, offset=start)
        return a if width == 1 else a.reshape(acc.count, width)

    return gltf, arr


def _validate(path: Path) -> dict:
    node = shutil.which("node")
    if node is None or not (TOOLS / "node_modules" / "gltf-validator").is_dir():
        pytest.skip("the Khronos glTF validator is not installed (Node.js, npm install --prefix tools)")
    proc = subprocess.run([node, str(TOOLS / "gltf_validate.mjs"), str(path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return json.loads(proc.stdout)


# ------------------------------------------------------------------------------------------- Live Link Face
@pytest.mark.parametrize("rate", [60.0, 30.0, 24.0])
def test_livelinkface_round_trip_is_the_takes_arkit_weights(stage, saved, tmp_path, rate):
    from puppet.capture.formats import livelinkface

    take = rig_take(stage, rate, 2.0)
    src = write_take(take, tmp_path / "t.take")
    out = tmp_path / "take.csv"
    assert (
        cli_main(["export", str(src), "--to", str(out), "--as", "livelinkface", "--model", str(saved["rig"])]) == 0
    )
    cap = livelinkface.read(out)
    want = arkit_from_rig(stage.model.rig_weights(take.coeffs.astype(np.float64)), stage.model.rig_names)
    assert cap.names == list(ARKIT_NAMES) and cap.n_frames == take.n_frames
    np.testing.assert_allclose(cap.weights, want, atol=1e-4)
    assert cap.rate == rate
    np.testing.assert_allclose(cap.times, take.times, atol=1e-6)
    assert cap.head is None and cap.eyes is None  # written as zeros: "no rotation"
    lines = out.read_text().splitlines()
    header = lines[0].split(",")
    assert header[:2] == ["Timecode", "BlendshapeCount"] and len(header) == 2 + 52 + 9
    frames = [float(line.split(",")[0].rsplit(":", 1)[1]) for line in lines[1:]]
    assert all(re.fullmatch(r"\d\d:\d\d:\d\d:\d\d\.\d{3}", line.split(",")[0]) for line in lines[1:])
    # Unreal's importer takes the timecode's base to be 60 when some frame field exceeds 30, else 30
    assert (max(frames) > 30) == (rate > 30)


def test_livelinkface_of_a_take_off_its_grid_is_sampled_at_its_rate(stage, tmp_path):
    from puppet.capture.formats import livelinkface

    take = rig_take(stage, 60.0, 1.5)
    jitter = np.random.default_rng(1).uniform(-0.003, 0.003, take.n_frames)
    jitter[0] = 0.0
    off = Take(take.times + jitter, take.coeffs, metadata=take.metadata)
    path = export_take(off, tmp_path / "off.csv", stage.model, progress=False, dialect="livelinkface")
    cap = livelinkface.read(path)
    assert cap.rate == 60.0 and cap.n_frames == round(off.duration * 60.0)


def test_livelinkface_from_a_model_without_a_rig_is_one_line_naming_the_fix(marker_model, saved, tmp_path, capsys):
    take = Take(np.arange(10) / 30.0, np.zeros((10, marker_model.k)), metadata={"rate": 30.0})
    src = write_take(take, tmp_path / "m.take")
    argv = ["export", str(src), "--to", str(tmp_path / "m.csv"), "--as", "livelinkface"]
    assert cli_main([*argv, "--model", str(saved["markers"])]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("facepuppet: error: ")
    assert "no rig" in err and "--to take.csv" in err
    assert not (tmp_path / "m.csv").exists()


def test_export_dialects_are_checked_before_anything_is_read(tmp_path, capsys):
    missing = str(tmp_path / "nosuch.take")
    assert cli_main(["export", missing, "--to", str(tmp_path / "a.csv"), "--as", "unreal"]) == 2
    err = capsys.readouterr().err
    assert "no .csv dialect 'unreal'" in err and "coeffs, livelinkface" in err
    assert cli_main(["export", missing, "--to", str(tmp_path / "a.glb"), "--as", "livelinkface"]) == 2
    assert "has one layout" in capsys.readouterr().err


def test_the_default_csv_dialect_stays_the_coefficients(marker_model, tmp_path):
    take = Take(np.arange(5) / 30.0, np.ones((5, marker_model.k)), metadata={"rate": 30.0})
    for dialect in (None, "coeffs"):
        path = export_take(take, tmp_path / "c.csv", marker_model, progress=False, dialect=dialect)
        assert path.read_text().splitlines()[0].startswith("time,pc1,")


# ------------------------------------------------------------------------------------------- glTF, rig model
@pytest.fixture(scope="module")
def rig_glb(stage, tmp_path_factory):
    take = rig_take(stage, 30.0, 1.0, start=200)
    path = export_take(take, tmp_path_factory.mktemp("rig") / "head.glb", stage.model, progress=False)
    return take, path


def test_rig_glb_targets_are_the_rigs_shapes_by_their_arkit_names(stage, rig_glb):
    from puppet.face.rig import load_rig

    _, path = rig_glb
    gltf, _ = _glb_arrays(path)
    mesh = gltf.meshes[next(n.mesh for n in gltf.nodes if n.name == "face")]
    names = mesh.extras["targetNames"]
    assert names == stage.model.rig_names == list(load_rig().names)
    assert len(mesh.primitives[0].targets) == len(names) == 57
    # every ARKit shape but TongueOut (which the ICT head lacks) drives targets of this file by name
    missing = [a for a in ARKIT_NAMES if not rig_targets(a, names)]
    assert missing == ["TongueOut"]
    assert {"eyeBlink_L", "jawOpen", "mouthSmile_R", "browInnerUp_L", "browInnerUp_R"} <= set(names)
    assert gltf.scenes[0].extras["morph_targets"] == "rig"


def test_rig_glb_plays_the_rigs_geometry_with_weights_in_unit_range(stage, rig_glb):
    from puppet.face.rig import load_rig

    take, path = rig_glb
    model, rig = stage.model, load_rig()
    gltf, arr = _glb_arrays(path)
    prim = gltf.meshes[0].primitives[0]
    weights = arr(gltf.animations[0].samplers[0].output).reshape(take.n_frames, -1)
    assert weights.min() >= 0.0 and weights.max() <= 1.0
    np.testing.assert_array_equal(weights, model.rig_weights(take.coeffs.astype(np.float64)).astype(np.float32))
    assert (model.rig_weights(take.coeffs.astype(np.float64), clip=False) < 0).any()  # clipping was needed
    kept = morph_face(take, model).rig_vertices
    rest = arr(prim.attributes.POSITION).astype(np.float64)
    np.testing.assert_allclose(rest, rig.neutral[kept] * 0.01, atol=1e-8)
    for f in (0, 11, 29):
        blended = rest + sum(w * arr(t["POSITION"]) for w, t in zip(weights[f], prim.targets, strict=True))
        want = rig.geometry(model.rig_weights(take.coeffs[f].astype(np.float64)))[kept] * 0.01
        np.testing.assert_allclose(blended, want, atol=1e-7)
        assert all("NORMAL" in t for t in prim.targets)
    # the markers node moves with the head
    mnode = next(n for n in gltf.nodes if n.name == "markers")
    mprim = gltf.meshes[mnode.mesh].primitives[0]
    verts = [int(v) for v in model.metadata["rig"]["markers"].values()]
    pts = arr(mprim.attributes.POSITION) + sum(
        w * arr(t["POSITION"]) for w, t in zip(weights[11], mprim.targets, strict=True)
    )
    want = rig.geometry(model.rig_weights(take.coeffs[11].astype(np.float64)))[verts] * 0.01
    np.testing.assert_allclose(pts, want, atol=1e-7)


def test_rig_glb_leaves_out_the_hidden_helper_layers(stage, rig_glb):
    from puppet.face.rig import load_rig
    from puppet.render.paint import RIG_PARTS

    take, path = rig_glb
    rig = load_rig()
    kept = set(morph_face(take, stage.model).rig_vertices.tolist())
    hidden = [p for p in rig.parts if RIG_PARTS.get(p.removesuffix("_left").removesuffix("_right")) == "hidden"]
    assert len(hidden) == 6
    for part in hidden:
        assert not kept & set(rig.part(part).tolist())
    for part in ("face", "teeth", "eyeball_left", "eyelashes_right"):
        assert set(rig.part(part).tolist()) <= kept
    gltf, _ = _glb_arrays(path)
    assert gltf.accessors[gltf.meshes[0].primitives[0].attributes.POSITION].count == len(kept)


def test_rig_glb_passes_the_khronos_validator(rig_glb):
    report = _validate(rig_glb[1])
    assert report["issues"]["numErrors"] == 0 and report["issues"]["numWarnings"] == 0, report["issues"]
    assert report["info"]["hasMorphTargets"] and report["info"]["animationCount"] == 1


def test_the_fox_is_not_mistaken_for_the_rigs_head(stage):
    from puppet.face.faces import default_new_face

    assert shipped_rig_of(stage.model) is not None
    assert shipped_rig_of(default_new_face(stage.model)) is None


# ------------------------------------------------------------------------------------------- glTF weights range
def test_weights_stay_in_unit_range_however_far_the_take_goes(stage, marker_model):
    rng = np.random.default_rng(5)
    for model in (stage.model, marker_model):
        c = rng.normal(0.0, 3.0, (40, model.k))
        c[7] = 8.0  # far outside the valid space
        c[8] = -8.0
        take = Take(np.arange(40) / 30.0, c, metadata={"rate": 30.0})
        face = morph_face(take, model, levels=1)
        assert face.weights.min() >= 0.0 and face.weights.max() <= 1.0
        if face.kind == "components":  # the split reconstructs every coefficient, however large
            from puppet.render.mesh import FaceMesh

            surface = FaceMesh.from_model(model, levels=1)
            for f in (7, 8, 20):
                np.testing.assert_allclose(face.surface(face.weights[f]), surface.surface(c[f]) * 1e-3, atol=1e-7)


def test_split_coefficients_gives_each_side_its_own_target():
    c = np.array([[1.0, 0.5, -2.0], [-0.5, 2.0, -1.0], [0.0, 1.0, -0.5]])
    scales, w = split_coefficients(c, limits=np.array([3.0, 3.0, 3.0]))
    np.testing.assert_allclose(
        scales, [[1.0, -0.5], [2.0, -3.0], [3.0, -2.0]]
    )  # never <0: the limit; never >0 too
    np.testing.assert_allclose(w[:, 0::2] * scales[:, 0] + w[:, 1::2] * scales[:, 1], c)
    assert w.dtype == np.float32 and w.min() >= 0 and w.max() <= 1
    np.testing.assert_allclose(w[1], [0.0, 1.0, 1.0, 0.0, 0.0, 0.5])


# ------------------------------------------------------------------------------------------- MP4
def _atoms(path: Path) -> list[str]:
    """The MP4's top-level atoms in file order."""
    data = path.read_bytes()
    out, pos = [], 0
    while pos + 8 <= len(data):
        size = int.from_bytes(data[pos : pos + 4], "big")
        kind = data[pos + 4 : pos + 8].decode("latin-1")
        if size == 1:
            size = int.from_bytes(data[pos + 8 : pos + 16], "big")
        out.append(kind)
        if size < 8:
            break
        pos += size
    return out


def test_mp4_has_its_index_before_its_frames(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    from puppet.export.video import VideoWriter

    path = tmp_path / "clip.mp4"
    with VideoWriter(path, (64, 48), 30.0) as out:
        for i in range(12):
            out.write(np.full((48, 64, 3), i * 20, dtype=np.uint8))
    atoms = _atoms(path)
    assert "moov" in atoms and "mdat" in atoms
    assert atoms.index("moov") < atoms.index("mdat"), atoms
