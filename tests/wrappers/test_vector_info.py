"""The vector face's compiled bookkeeping against its numpy form (the expressions it replaced)."""

from __future__ import annotations

import numpy as np
import pytest

from cbf_gym.control.horizon_kernels import KIND_NONE
from cbf_gym.wrappers.vector_info import info_kernel, scale_kernel

U_MAX = np.array([2.0, 1.5])


def _oracle(proposed, u, ok, delta, kind, clear, active, shortcut, live, threshold, counters):
    steps, interventions, infeasible, unverified, correction_sum = (c.copy() for c in counters)
    d = u - proposed
    correction = np.hypot(d[:, 0], d[:, 1])
    intervened = correction > threshold
    kind_out = np.where(live, kind, KIND_NONE)
    steps += live
    interventions += live & intervened
    infeasible += live > ok
    correction_sum += correction * live
    unverified += live & (kind_out == KIND_NONE)
    info = {"executed": u.copy(), "normalised": u / U_MAX, "correction": correction, "intervened": intervened,
            "slack": np.where(ok, delta, np.nan), "active": active & ~shortcut[:, None], "kind": kind_out,
            "clearance": np.where(live, clear, np.nan)}
    return info, (steps, interventions, infeasible, unverified, correction_sum)


def _case(rng: np.random.Generator, n: int, r: int):
    proposed = rng.uniform(-1, 1, (n, 2)) * U_MAX
    u = proposed.copy()
    moved = rng.random(n) < 0.5
    u[moved] += rng.normal(0, 0.3, (int(moved.sum()), 2))
    u[0] = proposed[0] + [5e-4, 0.0]  # a correction under the default threshold
    ok = rng.random(n) < 0.8
    delta = np.where(ok, rng.random(n), np.nan)
    kind = rng.integers(0, 4, n).astype(np.int8)
    clear = rng.normal(0.2, 0.1, n)
    active = rng.random((n, r)) < 0.3
    shortcut = rng.random(n) < 0.3
    live = rng.random(n) < 0.8
    return proposed, u, ok, delta, kind, clear, active, shortcut, live


@pytest.mark.parametrize("count", [True, False])
def test_info_kernel_matches_numpy(count: bool) -> None:
    rng = np.random.default_rng(3)
    n, r = 40, 7
    args = _case(rng, n, r)
    counters = (rng.integers(0, 50, n), rng.integers(0, 5, n), rng.integers(0, 5, n), rng.integers(0, 5, n),
                rng.random(n))
    mine = tuple(c.copy() for c in counters)
    outs = (np.empty((n, 2)), np.empty((n, 2)), np.empty(n), np.empty(n, dtype=np.bool_), np.empty(n),
            np.empty((n, r), dtype=np.bool_), np.empty(n, dtype=np.int8), np.empty(n))
    proposed, u, ok, delta, kind, clear, active, shortcut, live = args
    info_kernel(proposed, u, U_MAX, ok, delta, kind, clear, active, shortcut, live, 1e-3, count, *mine, *outs)
    want, want_counters = _oracle(*args, 1e-3, counters)
    for name, got in zip(want, outs, strict=True):
        np.testing.assert_array_equal(got, want[name], err_msg=name)
    for got, expected, before in zip(mine, want_counters, counters, strict=True):
        np.testing.assert_array_equal(got, expected if count else before)
    assert not outs[3][0] and outs[3].any()  # world 0's 0.5 mm correction is under the 1 mm threshold


def test_scale_kernel_clips_scales_and_flags_non_finite() -> None:
    a = np.array([[0.5, -0.5], [3.0, -7.0], [-0.0, 1.0]])
    out = np.empty_like(a)
    assert scale_kernel(a, U_MAX, out)
    np.testing.assert_array_equal(out, np.clip(a, -1, 1) * U_MAX)
    assert np.signbit(out[2, 0])  # −0 stays −0, as numpy's clip keeps it
    for bad in (np.nan, np.inf, -np.inf):
        b = a.copy()
        b[1, 1] = bad
        assert not scale_kernel(b, U_MAX, np.empty_like(b))
