"""The ICT face rig: it loads, its geometry is the neutral plus the weighted shapes, the shipped marker file is what
the derivation gives (mirrored, each marker in its region), and captures solve back onto it: exactly for captures
made from the rig, sanely for real MediaPipe landmarks of people speaking."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import lsq_linear
from scipy.spatial.transform import Rotation

from puppet.capture.capture import Capture
from puppet.capture.formats import read_capture
from puppet.capture.layout import DEFAULT_LAYOUT
from puppet.face.rig import (
    MEDIAPIPE_68,
    FaceRig,
    RigError,
    derive_layout_correspondence,
    load_rig,
    markers_json,
)
from puppet.face.rig_solve import (
    REGULARISATION,
    RigSolver,
    SolveResult,
    box_qp,
    capture_correspondence,
    solve_capture,
)
from puppet.resources import data_path
from tests.shared_data import MEDIAPIPE, SHARED_DATA

GRID_CLIPS = sorted((SHARED_DATA / "speech-landmarks").glob("*_mp468.csv"))

# What the markers cannot see (observability under 1 mm at full weight, see RigSolver.observability): the pupils
# move no face marker at all; the eye-look shapes move the lids by a fraction of a millimetre (the eyeballs carry
# no marker); cheekRaiser and cheekSquint move the cheek markers almost alike, so only their sum is seen; eyeWide
# barely moves the lid markers beyond what eyeBlink does, and with 39 markers mouthLowerDown is nearly
# jawOpen + mouthShrugLower.
POORLY_SEEN = {
    "layout39": {
        "PupilDilate_L", "PupilDilate_R", "cheekRaiser_L", "cheekRaiser_R", "cheekSquint_L", "cheekSquint_R",
        "eyeLookDown_L", "eyeLookDown_R", "eyeLookIn_L", "eyeLookIn_R", "eyeLookOut_L", "eyeLookOut_R",
        "eyeLookUp_L", "eyeLookUp_R", "eyeWide_L", "eyeWide_R", "mouthLowerDown_L", "mouthLowerDown_R",
    },
    "ibug68": {
        "PupilDilate_L", "PupilDilate_R", "cheekRaiser_L", "cheekRaiser_R", "cheekSquint_L", "cheekSquint_R",
        "eyeLookIn_L", "eyeLookIn_R", "eyeLookOut_L", "eyeLookOut_R", "eyeLookUp_L", "eyeLookUp_R",
        "eyeSquint_L", "eyeSquint_R", "eyeWide_L", "eyeWide_R",
    },
}  # fmt: skip
SEEN_WELL_MM = 1.0


@pytest.fixture(scope="module")
def rig() -> FaceRig:
    return load_rig()


# ------------------------------------------------------------------------------------------------ the rig itself


def test_the_shipped_rig_loads(rig):
    assert rig.n_vertices == 26719 and rig.n_shapes == 57 and rig.units == "cm"
    assert rig.neutral.shape == (26719, 3) and rig.neutral.dtype == np.float32
    assert rig.deltas.shape == (57, 26719, 3) and rig.triangles.shape == (52220, 3)
    assert rig.landmark_vertices.shape == (68,) and len(rig.rigid_vertices) == 1487
    spans = sorted(rig.parts.values())
    assert spans[0][0] == 0 and spans[-1][1] == rig.n_vertices - 1
    assert all(b[0] == a[1] + 1 for a, b in zip(spans[:-1], spans[1:], strict=True))  # every vertex in one part
    assert {"face", "teeth", "eyeball_left", "eyelashes_right"} <= set(rig.parts)
    np.testing.assert_array_equal(rig.geometry(np.zeros(57)), rig.neutral)
    assert not rig.neutral.flags.writeable and not rig.deltas.flags.writeable
    assert rig.moving.shape == (26719,) and rig.moving.dtype == bool
    assert rig.moving[rig.markers("layout39")["CHIN"]] and not rig.moving.all()
    assert load_rig() is rig


def test_geometry_is_the_neutral_plus_the_weighted_shapes(rig):
    rng = np.random.default_rng(3)
    w = rng.uniform(0, 1, 57)
    expect = rig.neutral.astype(np.float64) + np.einsum("r,rvj->vj", w, rig.deltas.astype(np.float64))
    got = rig.geometry(w)
    assert got.shape == (26719, 3) and got.dtype == np.float32
    np.testing.assert_allclose(got, expect, atol=2e-5)
    batch = rng.uniform(0, 1, (3, 57))
    got = rig.geometry(batch)
    assert got.shape == (3, 26719, 3)
    np.testing.assert_allclose(got[2], rig.geometry(batch[2]), atol=1e-5)
    one = np.zeros(57)
    one[rig.index("jawOpen")] = 1.0
    np.testing.assert_allclose(rig.geometry(one), rig.neutral + rig.deltas[rig.index("jawOpen")], atol=1e-6)
    verts = [5, 17, 9000]
    B = rig.basis(verts)
    assert B.shape == (57, 9)
    np.testing.assert_array_equal(B[:, 3:6], rig.deltas[:, 17])  # x1 y1 z1 x2 y2 z2 ...
    with pytest.raises(RigError):
        rig.geometry(np.zeros(56))
    with pytest.raises(KeyError, match="jawOpen"):
        rig.index("JawOpen")


def test_a_missing_or_malformed_rig_is_a_one_line_error_naming_the_file(tmp_path):
    with pytest.raises(RigError) as err:
        FaceRig.load(tmp_path / "nope.npz")
    assert "nope.npz" in str(err.value) and "\n" not in str(err.value)
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip at all")
    with pytest.raises(RigError, match="bad.npz"):
        FaceRig.load(bad)
    partial = tmp_path / "partial.npz"
    np.savez(partial, neutral=np.zeros((3, 3), np.float32))
    with pytest.raises(RigError, match="lacks triangles, names, deltas"):
        FaceRig.load(partial)
    wrong = tmp_path / "wrong.npz"
    with np.load(data_path("ict_head.npz")) as d:
        arrays = {k: d[k] for k in d.files}
    arrays["deltas"] = arrays["deltas"][:, :10]
    np.savez(wrong, **arrays)
    with pytest.raises(RigError, match="wrong.npz.*deltas must be"):
        FaceRig.load(wrong)
    small = tmp_path / "small.npz"
    np.savez(
        small,
        neutral=np.eye(3, dtype=np.float32),
        triangles=np.array([[0, 1, 2]]),
        names=np.array(["a"]),
        deltas=np.zeros((1, 3, 3), np.float32),
        landmark_vertices=np.array([0]),
        rigid_vertices=np.array([1]),
        parts=json.dumps({"all": [0, 2]}),
    )
    (tmp_path / "small_markers.json").write_text("{not json", encoding="utf-8")
    with pytest.raises(RigError, match="small_markers.json"):
        FaceRig.load(small)
    (tmp_path / "small_markers.json").write_text(json.dumps({"layout39": {"CHIN": 99}}), encoding="utf-8")
    with pytest.raises(RigError, match="small.npz.*CHIN on no vertex"):
        FaceRig.load(small)
    (tmp_path / "small_markers.json").unlink()
    with pytest.raises(RigError, match="no layout39"):
        FaceRig.load(small).markers("layout39")


# ------------------------------------------------------------------------------------------------- the markers


def test_the_shipped_marker_file_is_what_the_derivation_gives(rig):
    shipped = json.loads(data_path("ict_head_markers.json").read_text(encoding="utf-8"))
    fresh = markers_json(rig)
    assert shipped == fresh
    assert list(shipped["layout39"]) == list(DEFAULT_LAYOUT.names)
    assert rig.markers("layout39") == derive_layout_correspondence(rig)
    assert shipped["ibug68"] == {str(i): int(v) for i, v in enumerate(rig.landmark_vertices)}
    assert [shipped["mediapipe68"][str(i)] for i in range(68)] == list(MEDIAPIPE_68)
    assert rig.markers("mediapipe68")["13"] == int(rig.landmark_vertices[62])  # inner upper lip


def test_mirror_pairs_are_mirrored(rig):
    pos = rig.neutral.astype(np.float64)
    m = rig.markers("layout39")
    for a, b in DEFAULT_LAYOUT.pairs:
        left, right = pos[m[DEFAULT_LAYOUT.names[a]]], pos[m[DEFAULT_LAYOUT.names[b]]]
        assert np.linalg.norm(left * [-1, 1, 1] - right) * 10 < 2.0, DEFAULT_LAYOUT.names[a]
        assert left[0] > 0.3 > -0.3 > right[0]  # _L on the subject's left, x > 0
    for i in DEFAULT_LAYOUT.midline:
        assert abs(pos[m[DEFAULT_LAYOUT.names[i]], 0]) < 1e-3


def _segment_distance(p: np.ndarray, poly: np.ndarray) -> float:
    """Distance from a point to a polyline."""
    a, b = poly[:-1], poly[1:]
    t = np.clip(((p - a) * (b - a)).sum(axis=1) / ((b - a) ** 2).sum(axis=1), 0, 1)
    return float(np.linalg.norm(a + t[:, None] * (b - a) - p, axis=1).min())


def test_each_marker_lies_in_its_region(rig):
    pos = rig.neutral.astype(np.float64)
    lm = pos[rig.landmark_vertices]
    m = rig.markers("layout39")
    face = rig.part("face")
    assert all(face[0] <= v <= face[-1] for v in m.values())
    corner_y = lm[[48, 54], 1].mean()
    eye_mid = {"L": lm[42:48].mean(axis=0), "R": lm[36:42].mean(axis=0)}
    contour = {
        "upper_lip": lm[48:55],
        "lower_lip": lm[[54, 55, 56, 57, 58, 59, 48]],
        "brows_L": lm[22:27],
        "brows_R": lm[17:22],
        "eyes_L": lm[[42, 43, 44, 45, 46, 47, 42]],
        "eyes_R": lm[[36, 37, 38, 39, 40, 41, 36]],
    }
    for name, v in m.items():
        p = pos[v]
        region = DEFAULT_LAYOUT.region_of(name)
        side = "L" if p[0] > 0 else "R"
        if region in ("upper_lip", "lower_lip"):
            assert _segment_distance(p, contour[region]) < 0.15, name  # on the outer lip line (cm)
            assert (p[1] > corner_y) == (region == "upper_lip"), name
        elif region == "mouth_corners":
            assert min(np.linalg.norm(lm[[48, 54]] - p, axis=1)) < 0.1, name
        elif region == "brows":
            assert _segment_distance(p, contour[f"brows_{side}"]) < 0.2, name
        elif region == "eyes":
            assert _segment_distance(p, contour[f"eyes_{side}"]) < 0.2, name
            assert (p[1] > eye_mid[side][1]) == ("UPPER" in name), name
        elif region == "nose":
            assert lm[33, 1] - 0.5 < p[1] < lm[[21, 22], 1].mean(), name  # between the nose base and the brows
            assert abs(p[0]) < lm[31:36, 0].max() + 0.3, name
        elif region == "forehead":
            above = p[1] > lm[17:27, 1].max() if name.startswith("FOREHEAD") else p[1] > eye_mid[side][1]
            assert above and (name.startswith("FOREHEAD") or abs(p[0]) > abs(lm[45, 0])), name
        elif region == "cheeks":
            assert lm[[40, 41, 46, 47], 1].min() > p[1] > corner_y, name  # below the eyes, above the mouth
            assert abs(lm[35, 0]) < abs(p[0]) < abs(lm[16, 0]), name
        elif region == "jaw":
            assert p[1] < lm[57, 1] and p[1] > lm[8, 1] - 0.5, name  # between the lower lip and the chin's bottom
            assert name.startswith("CHIN") or _segment_distance(p, lm[0:17]) < 1.5, name
        else:
            pytest.fail(f"unknown region {region}")
    assert m["NOSE_TIP"] == int(face[np.argmax(pos[face, 2])])


def test_each_marker_moves_with_the_shapes_of_its_feature(rig):
    m = rig.markers("layout39")
    for name, v in m.items():
        mag = np.linalg.norm(rig.deltas[:, v], axis=1)
        top = [rig.names[j] for j in np.argsort(-mag)[:3]]
        region = DEFAULT_LAYOUT.region_of(name)
        side = name.rstrip("0123456789")[-2:] if name.rstrip("0123456789")[-2:] in ("_L", "_R") else ""
        if region in ("brows", "forehead"):
            assert top[0].startswith("brow") and (not side or top[0].endswith(side)), (name, top)
        elif region == "eyes":
            assert f"eyeBlink{side}" in top, (name, top)
        elif region == "cheeks":
            assert top[0].startswith("cheek") and top[0].endswith(side), (name, top)
        elif region in ("upper_lip", "lower_lip", "mouth_corners"):
            assert top[0].startswith(("mouth", "jaw")), (name, top)
        elif region == "jaw":
            assert top[0] == "jawOpen", (name, top)


# ------------------------------------------------------------------------------------------------- the solver


def test_box_qp_is_the_bounded_least_squares_minimiser():
    rng = np.random.default_rng(0)
    for trial in range(30):
        n = int(rng.integers(3, 40))
        A = rng.normal(size=(60, n))
        if trial % 3 == 0:
            A[:, 1] = A[:, 0] + 1e-4 * rng.normal(size=60)  # near-duplicate columns
        b = A @ rng.uniform(-0.5, 1.5, n) + rng.normal(size=60)
        lam = 1e-4
        H, g = A.T @ A + lam * np.eye(n), A.T @ b
        x, solves = box_qp(H, g)
        ref = lsq_linear(
            np.vstack([A, np.sqrt(lam) * np.eye(n)]), np.r_[b, np.zeros(n)], (0, 1), "bvls", tol=1e-14
        )
        np.testing.assert_allclose(x, ref.x, atol=1e-7)
        assert x.min() >= 0 and x.max() <= 1 and solves >= 1
        warm, again = box_qp(H, g, x)
        np.testing.assert_allclose(warm, x, atol=1e-12)
        assert again <= 1  # one solve from the answer (none when every weight sits at a bound)


def _synthetic(rig: FaceRig, markers: dict[str, int], n: int, seed: int, shapes: list[int] | None = None):
    """A capture made from known rig weights (sparse, in [0, 1], some exactly 0 and 1) at the marker vertices, in
    mm, each frame moved by its own random rigid motion; no noise."""
    rng = np.random.default_rng(seed)
    pool = np.arange(rig.n_shapes) if shapes is None else np.asarray(shapes)
    W = np.zeros((n, rig.n_shapes))
    for i in range(n):
        pick = rng.choice(pool, min(len(pool), int(rng.integers(3, 9))), replace=False)
        W[i, pick] = rng.uniform(0, 1, len(pick))
        W[i, pick[0]] = 1.0
    verts = np.array(list(markers.values()))
    at_markers = rig.geometry(W)[:, verts].astype(np.float64)
    base = Rotation.from_rotvec(rng.normal(size=3) * 0.4)
    frames = np.empty_like(at_markers)
    for i in range(n):
        rot = (Rotation.from_rotvec(rng.normal(size=3) * 0.05) * base).as_matrix()
        frames[i] = 10.0 * at_markers[i] @ rot.T + rng.normal(size=3) * 40.0
    return W, at_markers, Capture(frames, list(markers), rate=60.0, units="mm")


@pytest.mark.parametrize("marker_set", ["layout39", "ibug68"])
def test_a_capture_made_from_the_rig_solves_back(rig, marker_set):
    markers = rig.markers(marker_set)
    solver = RigSolver(rig, markers)
    seen = solver.observability() * 10.0  # mm at full weight
    poorly = {rig.names[j] for j in np.flatnonzero(seen < SEEN_WELL_MM)}
    assert poorly == POORLY_SEEN[marker_set]
    W, at_markers, capture = _synthetic(rig, markers, 40, seed=1)
    result = solver.solve(capture)  # the scale is estimated
    assert isinstance(result, SolveResult) and result.weights.shape == (40, 57)
    assert result.scale == pytest.approx(0.1, rel=1e-4)
    assert np.nanmax(result.residual_mm) < 0.1 and result.mean_residual_mm < 0.01
    # the rig's markers are where the capture put them ...
    fitted = rig.geometry(result.weights)[:, solver.vertices].astype(np.float64)
    assert np.abs(fitted - at_markers).max() * 10.0 < 0.1
    # ... and every weight comes back, the faintly seen shapes too (the eye-look shapes move only the lids,
    # cheekRaiser and cheekSquint move the cheeks almost alike): the capture has no noise, so the solve picks a
    # tiny regularisation. Only the pupils, which move no vertex of the skin, cannot: they stay at 0
    assert result.meta["regularisation_chosen"] and result.meta["regularisation"] < 1e-6
    assert (seen >= SEEN_WELL_MM).sum() == 57 - len(POORLY_SEEN[marker_set])
    skin = [j for j, n in enumerate(rig.names) if not n.startswith("PupilDilate")]
    assert np.abs(result.weights - W)[:, skin].max() < 0.02
    assert np.abs(result.column("PupilDilate_L")).max() < 1e-6
    assert result.weights.min() >= 0 and result.weights.max() <= 1


def test_the_regularisation_follows_the_captures_noise(rig):
    markers = rig.markers("layout39")
    W, _, capture = _synthetic(rig, markers, 24, seed=3)
    rng = np.random.default_rng(3)
    lams, errors = [], []
    for noise_mm in (0.0, 0.02, 0.3):
        noisy = capture.copy(frames=capture.frames + rng.normal(size=capture.frames.shape) * noise_mm)
        result = RigSolver(rig, markers).solve(noisy, units_scale=0.1)
        lams.append(result.meta["regularisation"])
        errors.append(np.abs(result.weights - W).mean())
    assert lams[0] < lams[1] < lams[2] == REGULARISATION  # noisier, more regularised, up to the ceiling
    assert lams[1] == pytest.approx((0.002) ** 2, rel=0.6)  # about the noise's variance (cm^2)
    assert errors[0] < errors[1] < errors[2]
    fixed = RigSolver(rig, markers, regularisation=1e-3).solve(capture, units_scale=0.1)
    assert fixed.meta["regularisation"] == 1e-3 and not fixed.meta["regularisation_chosen"]
    assert np.abs(fixed.weights - W).max() > 0.02  # a large fixed one shrinks the faint shapes


@pytest.mark.parametrize("marker_set", ["layout39", "ibug68"])
def test_every_weight_comes_back_when_only_seen_shapes_act(rig, marker_set):
    markers = rig.markers(marker_set)
    solver = RigSolver(rig, markers)
    seen = [j for j, n in enumerate(rig.names) if n not in POORLY_SEEN[marker_set]]
    W, _, capture = _synthetic(rig, markers, 30, seed=2, shapes=seen)
    result = solver.solve(capture, units_scale=0.1)
    assert np.abs(result.weights - W).max() < 0.02  # all 57
    assert np.nanmax(result.residual_mm) < 0.1


def test_missing_markers_drop_out_of_their_frame(rig):
    markers = rig.markers("layout39")
    W, at_markers, capture = _synthetic(rig, markers, 12, seed=4, shapes=[rig.index("jawOpen"), 30, 45, 46, 2, 3])
    frames = capture.frames.copy()
    frames[3, [0, 5, 20, 33]] = np.nan
    frames[7, 3:] = np.nan  # three markers left, too few: the frame has no answer
    result = RigSolver(rig, markers).solve(capture.copy(frames=frames), units_scale=0.1)
    assert np.isnan(result.residual_mm[3, [0, 5, 20, 33]]).all() and np.isfinite(result.residual_mm[3, 1])
    assert np.isnan(result.weights[7]).all() and np.isnan(result.rotations[7]).all()
    ok = np.arange(12) != 7
    assert np.abs(result.weights[ok] - W[ok]).max() < 0.02
    assert np.nanmax(result.residual_mm) < 0.1


def test_the_weights_become_a_weight_capture(rig):
    markers = rig.markers("ibug68")
    W, _, capture = _synthetic(rig, markers, 8, seed=5)
    capture = Capture(capture.frames, [f"OF{i}" for i in range(68)], rate=30.0, start_time=2.0)
    assert capture_correspondence(rig, capture.names) == {f"OF{k}": v for k, v in markers.items()}
    result = solve_capture(capture, rig, units_scale=0.1)
    wc = result.to_weight_capture()
    assert wc.names == list(rig.names) and wc.weights.shape == (8, 57) and wc.rate == 30.0
    np.testing.assert_allclose(wc.times, np.arange(8) / 30.0)
    assert wc.meta["start_time"] == 2.0
    np.testing.assert_array_equal(wc.column("jawOpen"), result.column("jawOpen"))


def test_capture_names_pick_the_correspondence(rig):
    layout = capture_correspondence(rig, list(DEFAULT_LAYOUT.names))
    assert layout == rig.markers("layout39")
    mp = capture_correspondence(rig, [f"L{i}" for i in range(468)])
    assert len(mp) == 51 and mp["L13"] == int(rig.landmark_vertices[62]) and "L152" not in mp  # no jaw line
    assert len(capture_correspondence(rig, [f"L{i}" for i in range(468)], jaw_line=True)) == 68
    ibug = capture_correspondence(rig, [f"L{i}" for i in range(68)])
    assert ibug["L62"] == int(rig.landmark_vertices[62])
    with pytest.raises(RigError, match="no marker correspondence"):
        capture_correspondence(rig, ["a", "b", "c", "d"])


# ------------------------------------------------------------------------------------------------- real data


@pytest.mark.skipif(not MEDIAPIPE.is_file(), reason="MediaPipe canonical mesh not in ../shared/data/mesh")
def test_the_mediapipe_table_matches_the_canonical_mesh_on_the_rig(rig):
    """The community iBUG-68 subset of the FaceMesh, checked by geometry: aligned to the rig's landmarks by a
    similarity, each of its points (but the jaw line, a silhouette) lies near its rig landmark; the jaw-line
    points lie on the mesh's outline; left and right points are mirror images; the README's lip points."""
    from puppet.face.meshbind import load_mesh, similarity_from_pairs

    verts, faces = load_mesh(MEDIAPIPE)
    table = np.array(MEDIAPIPE_68)
    names = [str(i) for i in range(68)]
    inner = range(17, 68)
    scale, rot, shift = similarity_from_pairs(
        {str(i): verts[table[i]] for i in inner}, rig.neutral[rig.landmark_vertices], names
    )
    aligned = verts * scale @ rot.T + shift
    dist = np.linalg.norm(aligned[table] - rig.neutral[rig.landmark_vertices], axis=1) * 10.0  # mm
    assert np.median(dist[17:]) < 4.0 and dist[17:].max() < 12.0
    edges = np.sort(np.vstack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    uniq, count = np.unique(edges, axis=0, return_counts=True)
    outline = set(uniq[count == 1].ravel())
    assert set(table[:17]) <= outline
    mirrored = np.array([np.argmin(np.linalg.norm(verts - verts[t] * [-1, 1, 1], axis=1)) for t in table])
    ibug_mirror = [*range(16, -1, -1), *range(26, 16, -1), 27, 28, 29, 30, 35, 34, 33, 32, 31]
    ibug_mirror += [45, 44, 43, 42, 47, 46, 39, 38, 37, 36, 41, 40]
    ibug_mirror += [54, 53, 52, 51, 50, 49, 48, 59, 58, 57, 56, 55, 64, 63, 62, 61, 60, 67, 66, 65]
    np.testing.assert_array_equal(mirrored, table[ibug_mirror])
    assert (verts[table[36:42], 0] < 0).all() and (verts[table[42:48], 0] > 0).all()  # iBUG's right: x < 0
    assert (table[62], table[66], table[48], table[54], table[30]) == (13, 14, 61, 291, 4)


@pytest.mark.skipif(not GRID_CLIPS, reason="GRID MediaPipe landmark clips not in ../shared/data/speech-landmarks")
@pytest.mark.parametrize("path", GRID_CLIPS, ids=lambda p: p.name)
def test_real_speech_landmarks_solve_onto_the_rig(rig, path):
    capture = read_capture(path)
    result = solve_capture(capture, rig)
    assert len(result.markers) == 51 and capture.units == "px"
    assert np.isfinite(result.mean_residual_mm) and result.mean_residual_mm < 5.0
    assert np.isfinite(result.weights).all()
    opening = np.linalg.norm(capture.frames[:, 13] - capture.frames[:, 14], axis=1)
    r = np.corrcoef(opening, result.column("jawOpen"))[0, 1]
    assert r > 0.5, f"jawOpen follows the lip opening with r = {r:.2f}"
