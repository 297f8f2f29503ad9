"""Take edits: trim, retime, resample round trips within stated tolerances, smoothing, blending, poses."""

import numpy as np
import pytest

from devices.events import ControlEvent
from puppet.takes.edits import blend, from_poses, resample, retime, smooth, trim
from puppet.takes.take import Take

RATE = 60.0


def smooth_take(n: int = 600, rate: float = RATE, k: int = 4) -> Take:
    """Slow sines (0.3..1.2 Hz) in sigma, on the exact grid ``i / rate``."""
    t = np.arange(n) / rate
    freqs = np.linspace(0.3, 1.2, k)
    coeffs = (2.0 * np.sin(2 * np.pi * freqs * t[:, None] + np.arange(k))).astype(np.float32)
    events = [ControlEvent("d", "fader1", 0.25, 1.0), ControlEvent("d", "fader1", 0.5, 5.0)]
    return Take(t, coeffs, events, {"rate": rate, "slate": "s01_sh01_t001", "model_sha256": "abc", "summary": {}})


def test_trim_keeps_the_range_and_starts_it_at_zero():
    take = smooth_take()
    out = trim(take, 2.0, 4.0)
    assert out.n_frames == 120 and out.times[0] == 0.0
    np.testing.assert_array_equal(out.coeffs, take.coeffs[120:240])
    np.testing.assert_allclose(out.times, take.times[120:240] - 2.0)
    assert out.events == [] and trim(take, 0.5, None).events[0].t == pytest.approx(0.5)
    assert out.metadata["edits"] == [{"op": "trim", "start": 2.0, "end": 4.0}]
    assert out.metadata["model_sha256"] == "abc" and "summary" not in out.metadata
    assert take.n_frames == 600 and "edits" not in take.metadata  # the input is left alone
    with pytest.raises(ValueError, match="keeps no frame"):
        trim(take, 50.0, 60.0)


def test_retime_stretches_time_and_keeps_the_rate():
    take = smooth_take()
    slow = retime(take, 2.0)
    assert slow.rate == RATE and slow.n_frames == 2 * take.n_frames - 1
    # the frame at 2t is the original frame at t, exactly (linear, every other frame lands on one)
    np.testing.assert_array_equal(slow.coeffs[::2], take.coeffs)
    assert slow.events[1].t == pytest.approx(10.0)
    assert retime(take, new_duration=5.0).duration == pytest.approx(5.0, abs=1 / RATE)
    raw = retime(take, 0.5, keep_rate=False)
    assert raw.rate == 2 * RATE and raw.coeffs.tobytes() == take.coeffs.tobytes()


def test_resample_up_and_back_gives_the_original():
    """Linear: exact, since the doubled grid holds every original time. Cubic: within 1e-5 sigma (float32
    rounding at the knots), and its in-between frames follow the smooth curve within 1e-4 sigma."""
    take = smooth_take()
    up = resample(take, 2 * RATE)
    assert up.n_frames == 2 * take.n_frames - 1 and up.rate == 2 * RATE
    back = resample(up, RATE)
    assert back.times.tobytes() == take.times.tobytes()
    assert back.coeffs.tobytes() == take.coeffs.tobytes()

    up3 = resample(take, 2 * RATE, "cubic")
    back3 = resample(up3, RATE, "cubic")
    np.testing.assert_allclose(back3.coeffs, take.coeffs, rtol=0, atol=1e-5)
    k = take.k
    t = up3.times
    truth = 2.0 * np.sin(2 * np.pi * np.linspace(0.3, 1.2, k) * t[:, None] + np.arange(k))
    assert np.abs(up3.coeffs - truth).max() < 1e-4  # the cubic in-betweens
    assert np.abs(up.coeffs - truth).max() > 1e-3  # where linear ones cut corners
    assert back3.metadata["edits"][-1] == {
        "op": "resample",
        "rate": RATE,
        "method": "cubic",
        "from_rate": 2 * RATE,
    }


def test_smooth_removes_high_frequencies_without_lag():
    take = smooth_take()
    rng = np.random.default_rng(0)
    noisy = Take(
        take.times, take.coeffs + rng.normal(0, 0.3, take.coeffs.shape).astype(np.float32), [], {"rate": RATE}
    )

    def high(x: np.ndarray) -> float:  # energy above 8 Hz
        spec = np.abs(np.fft.rfft(x - x.mean(0), axis=0)) ** 2
        f = np.fft.rfftfreq(len(x), 1 / RATE)
        return float(spec[f > 8].sum())

    for method in ("butterworth", "gaussian"):
        out = smooth(noisy, 4.0, method=method)
        assert high(out.coeffs) < 0.05 * high(noisy.coeffs), method
        # zero phase: motion well below the cutoff stays where it was (a one-pass filter lags it by ~0.1 s,
        # which is ~1.4 sigma at 1.2 Hz and 2 sigma)
        clean = smooth(take, 4.0, method=method)
        assert np.abs(clean.coeffs - take.coeffs)[30:-30].max() < 0.08, method  # amplitude: 1-3% of 2 sigma
    with pytest.raises(ValueError, match="half the frame rate"):
        smooth(take, 40.0)


def test_blend_endpoints_and_crossfade():
    a = smooth_take()
    b = Take(a.times[::2] * 1.0, np.full((300, a.k), 1.5, np.float32), [], {"rate": 30.0, "slate": "other"})
    assert blend(a, b, 0.0).coeffs.tobytes() == a.coeffs.tobytes()
    np.testing.assert_array_equal(blend(a, b, 1.0).coeffs, np.full_like(a.coeffs, 1.5))
    half = blend(a, b)
    np.testing.assert_allclose(half.coeffs, (a.coeffs + 1.5) / 2, atol=1e-6)
    fade = blend(a, b, crossfade=2.0)
    assert fade.coeffs[0].tobytes() == a.coeffs[0].tobytes()
    np.testing.assert_array_equal(fade.coeffs[-1], np.full(a.k, 1.5, np.float32))
    mid = a.n_frames // 2
    assert np.all(fade.coeffs[: mid - 61] == a.coeffs[: mid - 61])  # before the fade: a exactly
    assert fade.metadata["edits"][-1]["other"] == "other"
    with pytest.raises(ValueError, match="coefficients"):
        blend(a, Take(a.times, np.zeros((a.n_frames, 2)), [], {}))


@pytest.mark.parametrize("method", ["linear", "cubic"])
def test_from_poses_passes_through_the_poses(method):
    poses = [(0.0, [0, 0, 0]), (0.5, [2.0, -1.0, 0.5]), (1.25, [0.0, 1.0, -2.0]), (2.0, [1.0, 1.0, 1.0])]
    take = from_poses(poses, rate=RATE, method=method)
    assert take.n_frames == 121 and take.rate == RATE and take.k == 3
    for t, c in poses:
        i = int(round(t * RATE))
        assert take.times[i] == pytest.approx(t, abs=1e-12)
        np.testing.assert_allclose(take.coeffs[i], c, atol=1e-6)
    between = take.coeffs[int(0.25 * RATE)]
    assert 0.2 < between[0] < 1.9  # an in-between, not a hold
    assert take.metadata["edits"] == [{"op": "from_poses", "poses": 4, "method": method}]
