"""Overdub passes: undriven components stay bit-identical, punch ranges hold, undo restores exactly."""

import numpy as np
import pytest

from puppet.takes.overdub import PassStack, overdub
from puppet.takes.take import Take


def take(seed: int, n: int = 300, k: int = 6, rate: float = 60.0, t0: float = 0.0) -> Take:
    rng = np.random.default_rng(seed)
    times = t0 + np.arange(n) / rate
    coeffs = np.cumsum(rng.standard_normal((n, k)) * 0.05, axis=0).astype(np.float32)
    return Take(times, coeffs, metadata={"rate": rate})


def test_undriven_components_keep_bit_identical_values():
    base, new = take(0), take(1)
    mask = np.array([True, False, False, True, False, False])
    out = overdub(base, new, mask)
    assert out.coeffs[:, ~mask].tobytes() == base.coeffs[:, ~mask].tobytes()
    np.testing.assert_array_equal(out.coeffs[:, mask], new.coeffs[:, mask])
    assert out.times.tobytes() == base.times.tobytes()
    assert base.coeffs[:, mask].tobytes() != out.coeffs[:, mask].tobytes()  # the base was not changed in place


def test_punch_in_and_out():
    base, new = take(0), take(1)
    mask = np.zeros(6, bool)
    mask[0] = True
    out = overdub(base, new, mask, punch=(1.0, 2.0))
    inside = (base.times >= 1.0) & (base.times <= 2.0)
    np.testing.assert_array_equal(out.coeffs[inside, 0], new.coeffs[inside, 0])
    assert out.coeffs[~inside].tobytes() == base.coeffs[~inside].tobytes()
    assert out.metadata["passes"][-1]["punch"] == [1.0, 2.0]


def test_a_shorter_pass_at_another_rate_only_covers_its_own_time():
    base = take(0)
    new = take(1, n=30, rate=30.0, t0=2.0)  # one second, from t = 2
    mask = np.ones(6, bool)
    out = overdub(base, new, mask)
    covered = (base.times >= 2.0) & (base.times < 3.0 + 1e-9)
    assert out.coeffs[~covered].tobytes() == base.coeffs[~covered].tobytes()
    # each base frame takes the pass's latest frame at or before it
    i = int(np.flatnonzero(covered)[5])
    j = int(np.searchsorted(new.times, base.times[i] + 1e-9) - 1)
    np.testing.assert_array_equal(out.coeffs[i], new.coeffs[j])


def test_undo_restores_the_take_underneath_exactly():
    stack = PassStack(take(0))
    first = stack.record(take(1), np.array([1, 0, 0, 0, 0, 0], bool))
    snapshot = first.coeffs.tobytes()
    stack.record(take(2), np.array([0, 0, 0, 1, 1, 0], bool))
    assert stack.current.coeffs.tobytes() != snapshot
    assert stack.undo().coeffs.tobytes() == snapshot
    assert stack.undo().coeffs.tobytes() == stack.base.coeffs.tobytes()
    assert stack.undo() is None


def test_mismatched_passes_are_refused():
    with pytest.raises(ValueError, match="mask"):
        overdub(take(0), take(1), np.ones(3, bool))
    with pytest.raises(ValueError, match="components"):
        overdub(take(0), take(1, k=4), np.ones(6, bool))
