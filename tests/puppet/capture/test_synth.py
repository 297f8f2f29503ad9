"""The synthetic capture generator: determinism, shape, dropouts, the rig, and the PCA ordering it is built for."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import find_peaks

from puppet.capture.capture import Capture
from puppet.capture.layout import DEFAULT_LAYOUT as L
from puppet.capture.synth import FACE_PARAMS, HEAD_PARAMS, PARAMS, deform, dropout_counts, pose, synthesize


@pytest.fixture(scope="module")
def clean():
    return synthesize(n_frames=2000, seed=3, noise_mm=0.0, dropouts=False, head_motion=False)


@pytest.fixture(scope="module")
def full():
    return synthesize(seed=0)


def _pca(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x = frames.reshape(len(frames), -1)
    x = x - x.mean(axis=0)
    u, s, vt = np.linalg.svd(x, full_matrices=False)
    return u * s, vt, s**2 / np.sum(s**2)


def test_capture_shape_rate_and_meta(full):
    cap, params = full
    assert isinstance(cap, Capture)
    assert cap.frames.shape == (2000, 39, 3)
    assert cap.frames.dtype == np.float64
    assert cap.rate == 15.0 and cap.units == "mm"
    assert cap.names == list(L.names)
    assert cap.meta["synthetic"] is True
    assert cap.meta["seed"] == 0
    assert cap.meta["generator"] == "puppet.capture.synth"
    assert set(params) == set(PARAMS)
    for v in params.values():
        assert v.shape == (2000,) and np.isfinite(v).all()


def test_other_length_and_rate():
    cap, params = synthesize(n_frames=123, rate=60.0, seed=5)
    assert cap.frames.shape == (123, 39, 3)
    assert cap.rate == 60.0
    assert all(v.shape == (123,) for v in params.values())
    with pytest.raises(ValueError):
        synthesize(n_frames=0)
    with pytest.raises(ValueError):
        synthesize(rate=0.0)


def test_deterministic_for_a_seed_and_differs_across_seeds():
    a, pa = synthesize(n_frames=400, seed=7)
    b, pb = synthesize(n_frames=400, seed=7)
    c, pc = synthesize(n_frames=400, seed=8)
    np.testing.assert_array_equal(a.frames, b.frames)
    for k in PARAMS:
        np.testing.assert_array_equal(pa[k], pb[k])
    assert a.meta == b.meta
    assert not np.allclose(pa["jaw_open"], pc["jaw_open"])
    assert np.nanmax(np.abs(a.frames - c.frames)) > 1.0


def test_switches_leave_other_streams_unchanged():
    _, p_full = synthesize(n_frames=300, seed=2)
    clean, p_clean = synthesize(n_frames=300, seed=2, noise_mm=0.0, dropouts=False, head_motion=False)
    for k in FACE_PARAMS:
        np.testing.assert_array_equal(p_full[k], p_clean[k])
    for k in HEAD_PARAMS:
        assert np.all(p_clean[k] == 0.0)
        assert p_full[k].std() > 0
    np.testing.assert_allclose(clean.frames, deform(p_clean, head=False))


def test_dropouts_as_documented(full):
    cap, _ = full
    missing = cap.missing
    # a marker is missing in all three coordinates or none
    assert np.array_equal(np.isnan(cap.frames).any(axis=2), np.isnan(cap.frames).all(axis=2))
    gaps = cap.meta["dropouts"]
    n_single, n_short, n_long = dropout_counts(2000)
    assert (n_single, n_short, n_long) == (20, 8, 2)
    lengths = sorted(length for _, _, length in gaps)
    assert len(gaps) == n_single + n_short + n_long
    assert lengths[:n_single] == [1] * n_single
    assert all(3 <= n <= 10 for n in lengths[n_single : n_single + n_short])
    assert all(30 <= n <= 60 for n in lengths[-n_long:])
    assert missing.sum() == sum(lengths)
    for name, start, length in gaps:
        m = L.index(name)
        assert missing[start : start + length, m].all()
        assert not missing[start - 1, m] and not missing[start + length, m]
        if length >= 30:
            assert name.startswith(("LIP_", "MOUTH_CORNER", "CHEEK"))
    assert not missing[0].any() and not missing[-1].any()
    assert missing.mean() < 0.01


def test_no_dropouts_no_nan():
    cap, _ = synthesize(n_frames=500, seed=1, dropouts=False)
    assert np.isfinite(cap.frames).all()
    assert cap.meta["dropouts"] == []


def test_noise_level():
    noisy, _ = synthesize(n_frames=500, seed=4, noise_mm=0.2, dropouts=False, head_motion=False)
    clean, _ = synthesize(n_frames=500, seed=4, noise_mm=0.0, dropouts=False, head_motion=False)
    resid = noisy.frames - clean.frames
    assert abs(resid.std() - 0.2) < 0.01
    assert abs(resid.mean()) < 0.01


def test_speech_like_parameters(clean):
    _, p = clean
    jaw = p["jaw_open"]
    assert 1.5 < jaw.std() < 5.0 and jaw.max() < 25.0
    # syllable-rate opening pulses (4-5 Hz while speaking) with pauses between phrases
    peaks, _ = find_peaks(jaw, prominence=1.0)
    seconds = len(jaw) / 15.0
    assert 2.0 < len(peaks) / seconds < 4.5
    assert 4.0 < len(peaks) / (seconds * (jaw > 2.0).mean()) < 6.5
    assert (jaw < 1.5).mean() > 0.2
    assert np.corrcoef(p["lip_protrude"], jaw)[0, 1] > 0.3
    assert np.corrcoef(p["lip_spread"], p["lip_protrude"])[0, 1] < -0.3
    assert abs(np.corrcoef(p["jaw_lateral"], jaw)[0, 1]) < 0.2
    blinks = np.diff((p["blink"] > 0.5).astype(int)) == 1
    assert 2000 / 15.0 / 8 < blinks.sum() < 2000 / 15.0 / 1.5


def test_rigid_markers_move_with_the_head_only(clean):
    cap, _ = clean
    rigid = L.rigid_indices()
    np.testing.assert_allclose(cap.frames[:, rigid], np.broadcast_to(L.neutral[rigid], (2000, len(rigid), 3)))


def test_pose_neutral_and_rig_directions():
    np.testing.assert_array_equal(pose({}), L.neutral)
    chin, lip_lo, lip_up = L.index("CHIN"), L.index("LIP_LOWER_C"), L.index("LIP_UPPER_C")
    opened = pose({"jaw_open": 10.0}) - L.neutral
    assert opened[chin, 1] < -10.0 and abs(opened[chin, 1]) > abs(opened[chin, 2])
    assert opened[lip_lo, 1] < -10.0
    assert abs(opened[lip_up, 1]) < 0.3 * abs(opened[lip_lo, 1])
    np.testing.assert_array_equal(opened[L.rigid_indices()], 0.0)
    side = pose({"jaw_lateral": 3.0}) - L.neutral
    np.testing.assert_allclose(side[chin], [3.0, 0.0, 0.0])
    pro = pose({"lip_protrude": 4.0}) - L.neutral
    corner_l, corner_r = L.index("MOUTH_CORNER_L"), L.index("MOUTH_CORNER_R")
    assert pro[lip_up, 2] > 3.0 and pro[corner_l, 0] < 0 < pro[corner_r, 0]
    spread = pose({"lip_spread": 3.0}) - L.neutral
    assert spread[corner_l, 0] > 2.0 and spread[corner_r, 0] < -2.0 and spread[corner_l, 1] > 0
    blink = pose({"blink": 1.0})
    eye_u, eye_l = L.index("EYE_UPPER_L"), L.index("EYE_LOWER_L")
    assert 0 < blink[eye_u, 1] - blink[eye_l, 1] < 3.0
    brow = pose({"brow": 4.0}) - L.neutral
    assert brow[L.index("BROW_MID_R"), 1] == pytest.approx(4.0)
    with pytest.raises(KeyError):
        pose({"smile": 1.0})


def test_symmetric_parameters_give_symmetric_faces():
    p = {"jaw_open": 8.0, "lip_protrude": 2.0, "lip_spread": 1.0, "cheek": 1.0, "brow": 2.0, "blink": 0.5}
    face = pose(p)
    np.testing.assert_allclose(L.mirror(face), face, atol=1e-9)
    lateral = pose({"jaw_lateral": 2.0})
    np.testing.assert_allclose(L.mirror(lateral), pose({"jaw_lateral": -2.0}), atol=1e-9)


def test_head_motion_is_rigid():
    p = {"jaw_open": 5.0, "head_yaw": 4.0, "head_pitch": -2.0, "head_roll": 1.0, "head_tx": 3.0, "head_tz": -2.0}
    moved, still = pose(p, head=True), pose(p)
    d_moved = np.linalg.norm(moved[:, None] - moved[None], axis=-1)
    d_still = np.linalg.norm(still[:, None] - still[None], axis=-1)
    np.testing.assert_allclose(d_moved, d_still, atol=1e-9)
    assert np.abs(moved - still).max() > 3.0
    seq = deform({k: np.full(3, v) for k, v in p.items()})
    np.testing.assert_allclose(seq, np.broadcast_to(moved, (3, 39, 3)))


def test_pca_component_1_is_jaw_opening_and_2_is_lateral_jaw(clean):
    cap, p = clean
    scores, vt, evr = _pca(cap.frames)
    r1 = np.corrcoef(scores[:, 0], p["jaw_open"])[0, 1]
    r2 = np.corrcoef(scores[:, 1], p["jaw_lateral"])[0, 1]
    assert abs(r1) > 0.95
    assert abs(r2) > 0.9
    # a clear margin over the rest
    assert evr[0] > 2 * evr[1] and evr[1] > 2 * evr[2]

    c1 = vt[0].reshape(39, 3) * np.sign(r1)  # sign: positive scores open the jaw
    c2 = vt[1].reshape(39, 3) * np.sign(r2)  # sign: positive scores slide the jaw to +x
    size = np.linalg.norm(c1, axis=1)
    top = [L.names[i] for i in np.argsort(size)[::-1][:5]]
    assert all(L.region_of(n) in ("jaw", "lower_lip") for n in top), top
    chin = c1[L.index("CHIN")]
    assert chin[1] < 0 and abs(chin[1]) > 0.75 * np.linalg.norm(chin)
    chin2 = c2[L.index("CHIN")]
    assert chin2[0] > 0 and abs(chin2[0]) > 0.9 * np.linalg.norm(chin2)
    # component 1 carries the lip protrusion: the lips come forward as the jaw opens
    assert c1[L.index("LIP_UPPER_C"), 2] > 0


def test_pca_ordering_survives_noise_dropouts_and_stabilisation(full):
    cap, p = full
    frames = cap.frames.copy()
    rigid = L.rigid_indices()
    ref = L.neutral[rigid]
    for i, f in enumerate(frames):  # Kabsch fit of the rigid markers to the neutral
        ok = np.isfinite(f[rigid]).all(axis=1)
        a, b = f[rigid][ok], ref[ok]
        ca, cb = a.mean(axis=0), b.mean(axis=0)
        u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
        d = np.sign(np.linalg.det(vt.T @ u.T))
        rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
        frames[i] = (f - ca) @ rot.T + cb
    x = frames.reshape(len(frames), -1)
    x = np.where(np.isfinite(x), x, np.nanmean(x, axis=0))
    scores, _, evr = _pca(x.reshape(frames.shape))
    assert abs(np.corrcoef(scores[:, 0], p["jaw_open"])[0, 1]) > 0.95
    assert abs(np.corrcoef(scores[:, 1], p["jaw_lateral"])[0, 1]) > 0.9
