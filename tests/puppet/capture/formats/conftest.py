"""Shared helpers for the capture format tests: random captures and the checks a round trip must pass."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[4]

if importlib.util.find_spec("puppet") is None:  # running the plain pytest script from a checkout
    sys.path.insert(0, str(REPO_ROOT))

from puppet.capture.capture import Capture  # noqa: E402


def _random_capture(
    seed: int = 0,
    n_frames: int = 40,
    names: list[str] | None = None,
    rate: float = 15.0,
    missing: float = 0.08,
    whole_frames_only: bool = False,
    start_time: float = 0.0,
) -> Capture:
    """A capture of face-sized random marker positions (mm) with some missing markers and one missing frame."""
    rng = np.random.default_rng(seed)
    if names is None:
        names = ["BROW_L", "Brow-R", "nose_tip", "LIP:UP", "chin", "M6"] + [f"mk{i}" for i in range(7, 13)]
    m = len(names)
    frames = rng.normal(0.0, 60.0, size=(n_frames, m, 3)) + rng.uniform(-5, 5, size=(1, m, 3))
    frames[:, :, 2] += 1000.0  # a camera a metre away: mixed magnitudes
    if whole_frames_only:
        gone = rng.random(n_frames) < missing
        frames[gone] = np.nan
    else:
        gone = rng.random((n_frames, m)) < missing
        frames[gone] = np.nan
        frames[n_frames // 2] = np.nan
    return Capture(frames=frames, names=names, rate=rate, start_time=start_time)


def _assert_same_capture(back: Capture, orig: Capture, *, names: bool = True, rate: bool = True) -> None:
    """Values equal within float32 tolerance, the same NaN pattern, and (optionally) the same names and rate."""
    assert back.frames.shape == orig.frames.shape
    np.testing.assert_array_equal(np.isnan(back.frames), np.isnan(orig.frames))
    np.testing.assert_allclose(back.frames, orig.frames, rtol=1e-6, atol=1e-4, equal_nan=True)
    if names:
        assert back.names == orig.names
    if rate:
        assert back.rate == pytest.approx(orig.rate, rel=1e-9)


@pytest.fixture
def random_capture():
    """Make a random capture: ``random_capture(seed, n_frames, names, rate, missing, whole_frames_only, ...)``."""
    return _random_capture


@pytest.fixture
def assert_same():
    """Check a read-back capture against the original: ``assert_same(back, orig, names=True, rate=True)``."""
    return _assert_same_capture
