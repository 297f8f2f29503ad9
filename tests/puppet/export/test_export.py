"""Exports of a take (puppet.export): coefficients as CSV, markers as TRC and C3D, glTF binary, MP4 video."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from puppet.cli.main import main as cli_main
from puppet.export import EXPORT_FORMATS, export_take
from puppet.export.gltf import build_gltf, split_coefficients
from puppet.export.markers import take_capture
from puppet.export.sampling import check_model, is_uniform, sample_take
from puppet.takes.take import Take

REPO_ROOT = Path(__file__).resolve().parents[3]
TOOLS = REPO_ROOT / "tools"


@pytest.fixture(scope="module")
def model():
    """The PCA face fitted from the embedded default capture."""
    from puppet.capture.formats import read_capture
    from puppet.face.fit import build_model
    from puppet.resources import synthetic_capture_path

    fitted, _ = build_model(read_capture(synthetic_capture_path()))
    return fitted


def smooth_take(model, seconds: float = 2.0, rate: float = 30.0, slate: str = "scene1 take3") -> Take:
    """A take of smooth coefficients (a sine of its own frequency and phase per component), on its frame grid."""
    t = np.arange(int(round(seconds * rate))) / rate
    i = np.arange(model.k)
    c = 1.5 * np.sin(2 * np.pi * (0.3 + 0.2 * i)[None, :] * t[:, None] + i[None, :]) * 0.8 ** i[None, :]
    return Take(t, c, metadata={"rate": rate, "slate": slate, "model_sha256": model.hash(), "k": model.k})


@pytest.fixture(scope="module")
def take(model):
    return smooth_take(model)


# ---------------------------------------------------------------------------------------------------- CSV
def test_csv_is_time_then_one_column_a_component(model, take, tmp_path):
    path = export_take(take, tmp_path / "take.csv", model, progress=False)
    lines = path.read_text().splitlines()
    assert lines[0] == "time," + ",".join(f"pc{i + 1}" for i in range(model.k))
    assert len(lines) == take.n_frames + 1
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 0], take.times, rtol=6e-9, atol=1e-12)  # 9 significant digits
    # %.9g keeps every float32 exactly
    np.testing.assert_array_equal(data[:, 1:].astype(np.float32), take.coeffs)


# ---------------------------------------------------------------------------------------------------- markers
@pytest.mark.parametrize("ext", [".trc", ".c3d"])
def test_markers_read_back_equal_the_reconstruction(model, take, tmp_path, ext):
    from puppet.capture.formats import read_capture

    path = export_take(take, tmp_path / f"take{ext}", model, progress=False)
    cap = read_capture(path)
    expected = model.reconstruct(take.coeffs.astype(np.float64), dtype=np.float64).reshape(take.n_frames, -1, 3)
    assert cap.names == model.names
    assert cap.rate == pytest.approx(take.rate)
    assert cap.units == model.metadata["units"] == "mm"
    assert cap.n_frames == take.n_frames
    np.testing.assert_allclose(cap.times, take.times, atol=1e-9)
    # C3D stores float32: within float32 rounding of the largest coordinate
    tol = 4 * np.finfo(np.float32).eps * np.abs(expected).max()
    np.testing.assert_allclose(cap.frames, expected, rtol=0, atol=tol)


def test_markers_of_a_take_off_its_grid_are_sampled_at_its_rate(model):
    rng = np.random.default_rng(3)
    base = smooth_take(model, seconds=1.0, rate=30.0)
    jittered = Take(base.times + rng.uniform(-0.004, 0.004, base.n_frames), base.coeffs, metadata=base.metadata)
    jittered.times[0] = 0.0
    assert is_uniform(base) and not is_uniform(jittered)
    cap = take_capture(jittered, model)
    assert cap.rate == 30.0
    assert cap.n_frames == round(jittered.duration * 30.0)
    t, c = sample_take(jittered, 30.0)
    np.testing.assert_allclose(cap.flat(), model.reconstruct(c.astype(np.float64), dtype=np.float64))


def test_sample_take_interpolates_linearly_between_frames(model):
    take = Take([0.0, 1.0], np.array([[0.0] * model.k, [2.0] * model.k]), metadata={"rate": 1.0})
    t, c = sample_take(take, 4.0)
    np.testing.assert_allclose(t, np.arange(8) / 4.0)
    np.testing.assert_allclose(c[:, 0], [0.0, 0.5, 1.0, 1.5, 2.0, 2.0, 2.0, 2.0])  # held after the last key


# ---------------------------------------------------------------------------------------------------- glTF
def _accessor_array(gltf, blob: bytes, index: int) -> np.ndarray:
    """An accessor's data as a numpy array (SCALAR flat, VECn as (count, n)), read from the GLB's buffer."""
    import pygltflib as g

    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    dtype = {g.FLOAT: np.float32, g.UNSIGNED_SHORT: np.uint16, g.UNSIGNED_INT: np.uint32}[acc.componentType]
    width = {"SCALAR": 1, "VEC3": 3}[acc.type]
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    arr = np.frombuffer(blob, dtype=dtype, count=acc.count * width, offset=start)
    return arr if width == 1 else arr.reshape(acc.count, width)


@pytest.fixture(scope="module")
def glb(model, take, tmp_path_factory):
    return export_take(take, tmp_path_factory.mktemp("glb") / "take.glb", model, progress=False)


def test_glb_animation_keys_are_the_take(model, take, glb):
    import pygltflib as g

    gltf = g.GLTF2().load(str(glb))
    blob = gltf.binary_blob()
    assert len(gltf.animations) == 1
    anim = gltf.animations[0]
    assert anim.name == take.slate
    assert len(anim.samplers) == 1
    sampler = anim.samplers[0]
    assert sampler.interpolation == "LINEAR"
    face_node = next(i for i, n in enumerate(gltf.nodes) if n.name == "face")
    targets = {(c.target.node, c.target.path) for c in anim.channels}
    assert (face_node, "weights") in targets
    assert all(c.sampler == 0 and c.target.path == "weights" for c in anim.channels)
    times = _accessor_array(gltf, blob, sampler.input)
    weights = _accessor_array(gltf, blob, sampler.output).reshape(take.n_frames, 2 * model.k)
    np.testing.assert_array_equal(times, take.times.astype(np.float32))
    # each component split into a + and a - weight, both in [0, 1], that give back the coefficient
    scales, want = split_coefficients(take.coeffs, model.limits)
    np.testing.assert_array_equal(weights, want)
    assert weights.min() >= 0.0 and weights.max() <= 1.0
    assert np.all((weights[:, 0::2] == 0) | (weights[:, 1::2] == 0))  # one side at a time
    back = weights[:, 0::2] * scales[:, 0] + weights[:, 1::2] * scales[:, 1]
    np.testing.assert_allclose(back, take.coeffs, atol=1e-6)
    np.testing.assert_allclose(scales[:, 0], take.coeffs.max(axis=0))
    np.testing.assert_allclose(scales[:, 1], take.coeffs.min(axis=0))
    assert gltf.scenes[0].extras["target_sigma"] == scales.tolist()
    acc = gltf.accessors[sampler.input]
    assert acc.min == [float(times.min())] and acc.max == [float(times.max())]


def test_glb_mesh_is_the_face_in_metres_with_the_components_as_morph_targets(model, take, glb):
    import pygltflib as g

    from puppet.render.mesh import FaceMesh

    gltf = g.GLTF2().load(str(glb))
    blob = gltf.binary_blob()
    node = next(n for n in gltf.nodes if n.name == "face")
    mesh = gltf.meshes[node.mesh]
    assert mesh.weights == [0.0] * (2 * model.k)
    assert mesh.extras["targetNames"] == [f"pc{i + 1}{s}" for i in range(model.k) for s in "+-"]
    (prim,) = mesh.primitives
    assert prim.mode == g.TRIANGLES and len(prim.targets) == 2 * model.k
    face = FaceMesh.from_model(model, levels=2)
    basis = face.surface_basis().astype(np.float64) * 0.001  # mm -> m
    pos = _accessor_array(gltf, blob, prim.attributes.POSITION)
    np.testing.assert_allclose(pos, basis[-1], rtol=1e-6, atol=1e-9)
    normals = _accessor_array(gltf, blob, prim.attributes.NORMAL)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)
    assert normals[:, 2].mean() > 0.5  # the face looks down +Z, towards a default camera; +Y is up
    tris = _accessor_array(gltf, blob, prim.indices).reshape(-1, 3)
    np.testing.assert_array_equal(tris, face.triangles)
    for index in [prim.attributes.POSITION] + [t["POSITION"] for t in prim.targets]:
        acc, data = gltf.accessors[index], _accessor_array(gltf, blob, index)
        assert acc.min == data.min(axis=0).tolist() and acc.max == data.max(axis=0).tolist()
    # a frame blended as an engine does it, from the animation's weights, is the subdivided face of that frame
    weights = _accessor_array(gltf, blob, gltf.animations[0].samplers[0].output).reshape(take.n_frames, -1)
    for f in (0, 17, 41):
        blended = pos.astype(np.float64) + sum(
            weights[f, j] * _accessor_array(gltf, blob, t["POSITION"]).astype(np.float64)
            for j, t in enumerate(prim.targets)
        )
        np.testing.assert_allclose(blended, face.surface(take.coeffs[f]) * 0.001, atol=1e-7)
    # every target carries the change of the normals at full weight (NORMAL deltas)
    for t in prim.targets:
        assert set(t) == {"POSITION", "NORMAL"}
    moved = pos.astype(np.float64) + _accessor_array(gltf, blob, prim.targets[0]["POSITION"])
    want = face.surface(np.eye(model.k)[0] * split_coefficients(take.coeffs)[0][0, 0])
    from puppet.face.meshbind import vertex_normals

    n_full = normals + _accessor_array(gltf, blob, prim.targets[0]["NORMAL"])
    n_want = vertex_normals(want, face.triangles)
    assert np.abs(moved - want * 0.001).max() < 1e-7
    assert np.einsum("ij,ij->i", n_full, n_want).min() > 0.999
    assert gltf.scenes[gltf.scene].extras["units"] == "m"
    assert gltf.scenes[gltf.scene].extras["scale_to_metres"] == 0.001


def test_glb_markers_node_moves_with_the_face(model, take, glb):
    import pygltflib as g

    gltf = g.GLTF2().load(str(glb))
    blob = gltf.binary_blob()
    index = next(i for i, n in enumerate(gltf.nodes) if n.name == "markers")
    mesh = gltf.meshes[gltf.nodes[index].mesh]
    (prim,) = mesh.primitives
    assert prim.mode == g.POINTS and mesh.extras["markerNames"] == model.names
    assert (index, "weights") in {(c.target.node, c.target.path) for c in gltf.animations[0].channels}
    weights = _accessor_array(gltf, blob, gltf.animations[0].samplers[0].output).reshape(take.n_frames, -1)
    pts = _accessor_array(gltf, blob, prim.attributes.POSITION).astype(np.float64) + sum(
        weights[5, j] * _accessor_array(gltf, blob, t["POSITION"]) for j, t in enumerate(prim.targets)
    )
    np.testing.assert_allclose(pts, model.markers(take.coeffs[5]) * 0.001, atol=1e-7)


def _validator() -> list[str]:
    node = shutil.which("node")
    if node is None:
        pytest.skip("Node.js is not installed (the glTF validator runs on it)")
    if not (TOOLS / "node_modules" / "gltf-validator").is_dir():
        pytest.skip("the Khronos glTF validator is not installed: npm install --prefix tools")
    return [node, str(TOOLS / "gltf_validate.mjs")]


def test_glb_passes_the_khronos_validator(glb):
    proc = subprocess.run([*_validator(), str(glb)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads(proc.stdout)
    issues = report["issues"]
    assert issues["numErrors"] == 0, issues["messages"]
    assert issues["numWarnings"] == 0, issues["messages"]
    assert report["info"]["hasMorphTargets"] and report["info"]["animationCount"] == 1


def test_validator_script_fails_on_an_invalid_file(tmp_path):
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"glTF\x02\x00\x00\x00\x10\x00\x00\x00not a real chunk")
    proc = subprocess.run([*_validator(), str(bad)], capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0


def test_glb_of_a_take_with_a_repeated_time_is_refused(model):
    take = Take([0.0, 0.5, 0.5], np.zeros((3, model.k)), metadata={"rate": 2.0})
    with pytest.raises(ValueError, match="increase strictly"):
        build_gltf(take, model)


# ---------------------------------------------------------------------------------------------------- video
def test_mp4_has_the_take_frames_at_its_rate(egl, model, tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    take = smooth_take(model, seconds=1.0, rate=30.0)
    path = export_take(take, tmp_path / "take.mp4", model, progress=False, size=(320, 240))
    frames, secs = imageio_ffmpeg.count_frames_and_secs(str(path))
    assert frames == 30
    assert secs == pytest.approx(1.0, abs=0.05)


def test_mp4_at_another_fps_samples_the_take(egl, model, tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    take = smooth_take(model, seconds=1.0, rate=30.0)
    path = export_take(take, tmp_path / "single.mp4", model, fps=12, single=True, progress=False, size=(160, 120))
    frames, secs = imageio_ffmpeg.count_frames_and_secs(str(path))
    assert frames == 12
    assert secs == pytest.approx(1.0, abs=0.1)
    meta = next(imageio_ffmpeg.read_frames(str(path)))
    assert meta["size"] == (160, 120)


# ---------------------------------------------------------------------------------------------------- dispatch
def test_unknown_extension_names_the_known_ones(model, take, tmp_path):
    with pytest.raises(ValueError) as info:
        export_take(take, tmp_path / "take.fbx", model, progress=False)
    for ext in EXPORT_FORMATS:
        assert ext in str(info.value)
    assert set(EXPORT_FORMATS) == {".csv", ".trc", ".c3d", ".glb", ".mp4"}


def test_a_take_of_another_model_is_refused_naming_both(model, take, tmp_path):
    other = take.copy()
    other.metadata["model_sha256"] = "0" * 64
    with pytest.raises(ValueError) as info:
        export_take(other, tmp_path / "take.trc", model, progress=False)
    assert "0" * 64 in str(info.value) and model.hash() in str(info.value)
    fewer = Take(take.times, take.coeffs[:, :2], metadata={"rate": 30.0})
    with pytest.raises(ValueError, match="components"):
        check_model(fewer, model)


# ---------------------------------------------------------------------------------------------------- command
@pytest.fixture
def export_cli(model, tmp_path):
    """``facepuppet export`` through the real command line, with a saved model; returns (exit status, stderr)."""
    model_path = tmp_path / "model.npz"
    model.save(model_path)

    def run(*argv: str) -> int:
        return cli_main(["export", *argv, "--model", str(model_path)])

    return run


def test_export_command_writes_the_file(export_cli, take, tmp_path):
    from puppet.takes.journal import write_take

    src = write_take(take, tmp_path / "take1.take")
    out = tmp_path / "take1.glb"
    assert export_cli(str(src), "--to", str(out), "--levels", "1") == 0
    assert out.read_bytes()[:4] == b"glTF"
    out = tmp_path / "take1.csv"
    assert export_cli(str(src), "--to", str(out)) == 0
    assert len(out.read_text().splitlines()) == take.n_frames + 1


def test_export_command_errors_are_one_clear_line(export_cli, model, take, tmp_path, capsys):
    from puppet.takes.journal import write_take

    assert export_cli(str(tmp_path / "nosuch.take"), "--to", str(tmp_path / "out.csv")) == 2
    assert "nosuch.take: no such take" in capsys.readouterr().err
    other = take.copy()
    other.metadata["model_sha256"] = "f" * 64
    src = write_take(other, tmp_path / "other.take")
    assert export_cli(str(src), "--to", str(tmp_path / "out.csv")) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("facepuppet: error: ")
    assert "f" * 64 in err and model.hash() in err
    assert export_cli(str(src), "--to", str(tmp_path / "out.xyz")) == 2
    assert "unknown export format '.xyz'" in capsys.readouterr().err
    assert export_cli(str(src), "--to", str(tmp_path / "out.obj")) == 2
    assert ".glb" in capsys.readouterr().err


def test_a_retargeted_mesh_face_exports_as_its_own_mesh(model, tmp_path):
    from puppet.face.meshbind import bind_markers, mesh_model
    from puppet.render.mesh import FaceMesh

    surf = FaceMesh.from_model(model, levels=2)
    verts = surf.S @ surf.mean
    corr = {n: i for i, n in enumerate(model.names)}
    face = mesh_model(model, bind_markers(verts, surf.triangles, model.mean.reshape(-1, 3), corr, model.names))
    times = np.arange(20) / 10.0
    coeffs = np.zeros((20, model.k), np.float32)
    coeffs[:, 0] = np.sin(times)
    take = Take(times, coeffs, metadata={"rate": 10.0, "model_sha256": model.hash()})
    out = export_take(take, tmp_path / "mesh.glb", model, right=face, progress=False)
    import pygltflib

    gltf = pygltflib.GLTF2().load(str(out))
    prim = gltf.meshes[0].primitives[0]
    assert gltf.accessors[prim.attributes.POSITION].count == len(verts)
    assert len(prim.targets) == 2 * model.k
    proc = subprocess.run([*_validator(), str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and json.loads(proc.stdout)["issues"]["numErrors"] == 0
