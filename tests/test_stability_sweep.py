"""A quick stability sweep (every condition, every method, short scenes): nothing raises, no
estimate breaks the Estimates contract, no NaN leaks into a valid estimate; and the boundary rule
on hand-made points."""
from __future__ import annotations

import math

import pytest

from bench.conditions import conditions
from bench.stability import SWEEP_METHODS, Point, boundary, run_sweeps


@pytest.fixture(scope="module")
def sweep():
    # the group delays only scale the noise sweep's CRB: any positive value serves the checks here
    points, _ = run_sweeps(quick=True, duration_s=2.5, delays={m: 0.05 for m in SWEEP_METHODS}, progress=False)
    return points


def test_every_condition_and_method_ran(sweep):
    expected = sum(len(c.points) for c in conditions(quick=True)) * len(SWEEP_METHODS)
    assert len(sweep) == expected


def test_no_crash_and_no_contract_breach_anywhere_in_the_sweep(sweep):
    crashes = [(p.condition, p.value, p.method, p.crash) for p in sweep if p.crash]
    breaches = [(p.condition, p.value, p.method, p.violations) for p in sweep if p.violations]
    assert crashes == [] and breaches == []


def test_valid_estimates_have_finite_errors(sweep):
    for p in sweep:
        if p.valid_fraction > 0:
            assert math.isfinite(p.rms_error_m_s2), (p.condition, p.value, p.method)


def _pts(scores, valid):
    return [Point("c", float(v), "m", "m", score=s, valid_fraction=f) for v, (s, f) in
            enumerate(zip(scores, valid))]


def test_boundary_is_the_first_value_above_twice_the_floor():
    cond = conditions()[0]
    b = boundary(cond, _pts([1.0, 1.5, 2.5, 1.0, 9.0], [1, 1, 1, 0.2, 0.1]))
    assert (b.floor, b.last_ok, b.fails_at, b.flagged_from) == (1.0, 1.0, 2.0, 3.0)
    assert b.unflagged_failures == (2.0,)  # past the boundary but still mostly valid
    calm = boundary(cond, _pts([1.0, 1.9, math.nan], [1, 1, 0.0]))
    assert calm.fails_at is None and calm.flagged_from == 2.0 and calm.unflagged_failures == ()
