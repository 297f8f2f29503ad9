"""Gap filling recovers held-out markers; stabilisation removes a known rigid head motion."""

import numpy as np
import pytest

from puppet.capture.capture import Capture
from puppet.capture.clean import clean, fill_gaps, interp_gap_frames, kabsch, stabilise
from puppet.capture.layout import DEFAULT_LAYOUT
from puppet.capture.synth import synthesize

# Stated tolerances: RMS error (mm) of a filled marker against the held-out truth of the synthetic speech
# capture, whose markers carry 0.2 mm noise per coordinate (0.35 mm as a 3-D distance).
SHORT_GAP_TOL_MM = 1.0  # cubic interpolation in time, gaps of up to 50 ms at 120 fps
LONG_GAP_TOL_MM = 0.6  # PCA imputation from the other markers, a 40-frame gap at 15 fps
NOISE_MM = 0.2


@pytest.fixture(scope="module")
def smooth():
    cap, params = synthesize(n_frames=600, seed=4, noise_mm=NOISE_MM, dropouts=False, head_motion=False)
    return cap


def rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def test_short_gaps_are_interpolated_within_tolerance():
    truth, _ = synthesize(n_frames=1200, rate=120.0, seed=4, noise_mm=NOISE_MM, dropouts=False, head_motion=False)
    assert interp_gap_frames(120.0) == 6
    held = truth.copy()
    rng = np.random.default_rng(0)
    for _ in range(40):
        m = int(rng.integers(held.n_markers))
        s = int(rng.integers(5, held.n_frames - 10))
        held.frames[s : s + int(rng.integers(1, 7)), m] = np.nan
    mask = held.missing
    filled, report = fill_gaps(held)
    assert not filled.missing.any()
    assert {g.method for g in report.gaps} == {"cubic"}
    err = np.linalg.norm(filled.frames[mask] - truth.frames[mask], axis=1)
    assert np.sqrt(np.mean(err**2)) < SHORT_GAP_TOL_MM
    # the known samples are untouched
    np.testing.assert_array_equal(filled.frames[~mask], truth.frames[~mask])


def test_gaps_at_15_fps_go_to_pca_which_beats_interpolation(smooth):
    held = smooth.copy()
    rng = np.random.default_rng(1)
    for _ in range(30):
        held.frames[int(rng.integers(5, 590)), int(rng.integers(39))] = np.nan
    mask = held.missing
    by_pca, report = fill_gaps(held)
    assert {g.method for g in report.gaps} == {"pca"}
    by_cubic, _ = fill_gaps(held, max_interp_gap=10)
    rms = [
        np.sqrt(np.mean(np.sum((f.frames[mask] - smooth.frames[mask]) ** 2, axis=1))) for f in (by_pca, by_cubic)
    ]
    assert rms[0] < rms[1]
    assert rms[0] < LONG_GAP_TOL_MM


def test_frames_with_too_few_markers_are_interpolated(smooth):
    held = smooth.copy()
    held.frames[100, :30] = np.nan  # most of one frame lost: PCA cannot predict it from 9 markers
    _, report = fill_gaps(held)
    assert {g.method for g in report.gaps} == {"cubic"}


def test_long_gap_is_imputed_from_the_other_markers(smooth):
    held = smooth.copy()
    m = held.index(next(n for n in DEFAULT_LAYOUT.names if "LIP_LOWER" in n))
    held.frames[200:240, m] = np.nan
    held.frames[0:20, held.index("CHIN")] = np.nan  # a gap at the start: nothing before it to interpolate from
    mask = held.missing
    filled, report = fill_gaps(held)
    assert sorted(g.method for g in report.gaps) == ["pca", "pca"]
    err = np.linalg.norm(filled.frames[mask] - smooth.frames[mask], axis=1)
    assert np.sqrt(np.mean(err**2)) < LONG_GAP_TOL_MM
    # far better than holding the last value
    hold = np.linalg.norm(smooth.frames[199, m] - smooth.frames[200:240, m], axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.5 * np.sqrt(np.mean(hold**2))


def test_report_names_every_gap():
    cap, _ = synthesize(n_frames=200, seed=1)
    _, report = fill_gaps(cap)
    assert report.missing_samples == int(cap.missing.sum())
    by = report.by_marker()
    for m in np.flatnonzero(cap.missing.any(axis=0)):
        assert cap.names[m] in by
    assert "missing" in report.summary()


def test_marker_missing_everywhere_is_reported_unfilled(smooth):
    held = smooth.copy()
    held.frames[:, 5] = np.nan
    filled, report = fill_gaps(held)
    assert [g.method for g in report.gaps] == ["unfilled"]
    assert np.isnan(filled.frames[:, 5]).all()
    assert not np.isnan(np.delete(filled.frames, 5, axis=1)).any()


def test_kabsch_recovers_a_known_transform():
    rng = np.random.default_rng(2)
    P = rng.standard_normal((10, 3))
    R = rotation(0.3, -0.2, 0.5)
    t = np.array([1.0, -2.0, 3.0])
    R2, t2 = kabsch(P, P @ R.T + t)
    np.testing.assert_allclose(R2, R, atol=1e-12)
    np.testing.assert_allclose(t2, t, atol=1e-12)


def test_stabilisation_removes_known_rigid_motion():
    smooth, _ = synthesize(n_frames=300, seed=4, noise_mm=0.0, dropouts=False, head_motion=False)
    rng = np.random.default_rng(5)
    n = smooth.n_frames
    angles = rng.uniform(-0.15, 0.15, size=(n, 3))
    shifts = rng.uniform(-10, 10, size=(n, 3))
    R = np.stack([rotation(*a) for a in angles])
    moved = smooth.copy(frames=np.einsum("nij,nmj->nmi", R, smooth.frames) + shifts[:, None, :])
    stab, _, _ = stabilise(moved)
    assert stab.meta["stabilised_on"] == list(DEFAULT_LAYOUT.rigid)
    # equal to the original up to one global rigid transform
    Rg, tg = kabsch(stab.frames.reshape(-1, 3), smooth.frames.reshape(-1, 3))
    back = stab.frames @ Rg.T + tg
    assert np.abs(back - smooth.frames).max() < 1e-6
    # the rigid markers no longer move at all
    rigid = [stab.index(r) for r in DEFAULT_LAYOUT.rigid]
    assert stab.frames[:, rigid].std(axis=0).max() < 1e-6
    assert moved.frames[:, rigid].std(axis=0).max() > 1.0


def test_stabilisation_falls_back_to_all_markers():
    rng = np.random.default_rng(0)
    base = rng.standard_normal((6, 3)) * 50
    R = np.stack([rotation(0, 0, a) for a in np.linspace(0, 0.5, 20)])
    frames = np.einsum("nij,mj->nmi", R, base)
    cap = Capture(frames, [f"P{i}" for i in range(6)], 30.0)
    stab, _, _ = stabilise(cap)
    assert stab.meta["stabilised_on"] == cap.names
    assert stab.frames.std(axis=0).max() < 1e-9


def test_clean_pipeline_fills_and_stabilises():
    cap, _ = synthesize(n_frames=300, seed=2)
    result = clean(cap)
    assert not result.capture.missing.any()
    assert result.stabilised_on == list(DEFAULT_LAYOUT.rigid)
    assert result.fill.missing_samples == int(cap.missing.sum())
    rigid = [cap.index(r) for r in DEFAULT_LAYOUT.rigid]
    assert result.capture.frames[:, rigid].std(axis=0).mean() < np.nanstd(cap.frames[:, rigid], axis=0).mean()
