"""Same input, same output whatever the chunking: random chunk sizes against one batch, every
registered method, on simulated data with spin reversals, quarter-turn sampling and lost samples."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from estimator import Estimates, Inputs, make_params, method_spec, method_specs
from estimator_support import fixed_batch, run, run_chunked, simulate, simulate_modified
from rigcore.batch import SampleBatch

FIELDS = ("t_s", "accel_m_s2", "omega_rad_s", "dc_m_s2")
BASE_PARAMS = {"demod": {"window_turns": 3, "calibration_s": 0.5}}
"""Parameters of a method's base case (lost samples and spin reversals) other than its defaults."""


def _with_gaps(batch: SampleBatch) -> SampleBatch:
    """Drop a few runs of rows (lost samples: sequence-number jumps)."""
    keep = np.ones(len(batch), bool)
    for start, n in ((3000, 40), (9000, 1), (14000, 700)):
        keep[start:start + n] = False
    idx = np.flatnonzero(keep)
    return SampleBatch(batch.t_s[idx], batch.accel_m_s2[idx], batch.angle_rad[idx],
                       batch.disc_rate_rad_s[idx], batch.seq[idx])


def _inputs():
    rig, block = simulate("rate-steps", duration_s=5.0)
    gappy = _with_gaps(block.samples)
    rig_q, block_q = simulate("paper-table1", duration_s=20.0)
    # discs spinning up from rest (no turns at first), the disc about Z slower than the others
    rig_s, block_s = simulate_modified("white-noise-4k", 5.0, rig={"start_from_rest": True,
                                                                   "disc_rates_rad_s": (100.0, -100.0, 12.0)},
                                       discs={"spin_up_tau_s": 1.0})
    base = {s.name: (s.name, rig, gappy if s.inputs is Inputs.DISCS else fixed_batch(block),
                     BASE_PARAMS.get(s.name, {})) for s in method_specs()}
    return base | {
        "demod-2w": ("demod", rig, gappy, {"harmonics_2w": True, "trend": False, "rate_hz": 333.0}),
        "demod-quarter": ("demod", rig_q, block_q.samples, {"window_turns": 2}),
        "quarter-turn-quarter": ("quarter-turn", rig_q, block_q.samples, {"calibration_s": 1.0}),
        "quarter-turn-stopped": ("quarter-turn", rig_s, block_s.samples, {"stopped_interval_s": 0.05}),
        "strapdown-avg": ("strapdown", rig, _with_gaps(fixed_batch(block)), {"rate_hz": 37.0}),
    }


INPUTS = _inputs()
ONE_SHOT = {}


def _one_shot(case):
    if case not in ONE_SHOT:
        method, rig, batch, params = INPUTS[case]
        ONE_SHOT[case] = run(method, rig, batch, **params)
    return ONE_SHOT[case]


def _check_same(ref, got):
    assert len(ref) > 20 and len(got) == len(ref)
    for f in FIELDS:
        a, b = getattr(ref, f), getattr(got, f)
        assert np.array_equal(np.isnan(a), np.isnan(b)), f
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12, equal_nan=True, err_msg=f)
    assert np.array_equal(ref.valid, got.valid) and np.array_equal(ref.reason, got.reason)


@pytest.mark.parametrize("case", list(INPUTS))
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sizes=st.lists(st.one_of(st.integers(1, 5), st.integers(6, 400), st.integers(401, 3000)),
                      min_size=1, max_size=30))
def test_output_does_not_depend_on_chunking(case, sizes):
    """Chunks of the drawn sizes (boundaries anywhere), then the rest in chunks of 4096 rows."""
    method, rig, batch, params = INPUTS[case]
    _check_same(_one_shot(case), run_chunked(method, rig, batch, sizes, rest=4096, **params))


@pytest.mark.parametrize("case", list(INPUTS))
def test_one_to_three_rows_at_a_time(case):
    method, rig, batch, params = INPUTS[case]
    part = batch.slice(0, 6000 if rig.odr_hz else len(batch))
    _check_same(run(method, rig, part, **params), run_chunked(method, rig, part, [1, 2, 3], **params))


def test_the_inputs_exercise_what_they_should():
    from estimator import Invalid

    gaps = _one_shot("demod")
    assert (gaps.reason & Invalid.GAP).any() and (gaps.reason & Invalid.REVERSING).any()
    assert np.isfinite(gaps.omega_rad_s).any() and gaps.valid.mean() > 0.5
    assert _one_shot("quarter-turn-quarter").valid.mean() > 0.95
    stopped = _one_shot("quarter-turn-stopped")
    early = stopped.reason[stopped.t_s < 0.5]
    assert (early & Invalid.DISC_STOPPED).all() and (early == Invalid.DISC_STOPPED).sum() >= 4
    assert (stopped.reason & Invalid.NO_TURN).any() and stopped.valid.any()


RESTARTING = [case for case, (method, *_rest) in INPUTS.items() if method_spec(method).restarts is not None]


@pytest.mark.parametrize("case", RESTARTING)
def test_spans_started_where_the_method_says_give_the_same_estimates_bit_for_bit(case):
    """A method that declares restart rows (`MethodSpec.restarts`): fresh estimators on spans
    starting at such rows give, concatenated, exactly the estimates of one run over the whole."""
    method, rig, batch, params = INPUTS[case]
    can = method_spec(method).restarts(make_params(method, **params), batch.t_s)
    assert not can[0] and can.sum() > 10
    rows = np.flatnonzero(can)
    cuts = [0, *rows[[1, len(rows) // 3, len(rows) // 3 + 1, len(rows) - 2]], len(batch)]
    parts = [run(method, rig, batch.slice(a, b), **params) for a, b in zip(cuts[:-1], cuts[1:])]
    ref, got = _one_shot(case), Estimates.concat(parts)
    assert len(got) == len(ref) > 20
    for f in FIELDS + ("valid", "reason"):
        np.testing.assert_array_equal(getattr(got, f), getattr(ref, f), err_msg=f)
    # a cut anywhere else need not reproduce the whole run: the rule is what makes the split exact
    if params.get("rate_hz"):
        wrong = rows[len(rows) // 2] + 1
        split = Estimates.concat([run(method, rig, batch.slice(0, wrong), **params),
                                  run(method, rig, batch.slice(wrong, len(batch)), **params)])
        assert len(split) != len(ref) or not np.array_equal(split.accel_m_s2, ref.accel_m_s2, equal_nan=True)

