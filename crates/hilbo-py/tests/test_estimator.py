"""The metabolic estimators, breath by breath, with the breath filter."""

from __future__ import annotations

import math

import numpy as np
import pytest

import hilbo

A, B = 16.58, 4.51  # Brockway, kJ/L
RER = 0.85


def gases(power_w: float) -> tuple[float, float]:
    """VO2 and VCO2 (mL/min) of a power at RER 0.85 by Brockway."""
    vo2 = power_w * 60 / (A + B * RER)
    return vo2, RER * vo2


def breaths(c0: float, c: float, tau: float, seconds: float, noise: float, seed: int):
    rng = np.random.default_rng(seed)
    t = 0.0
    while t < seconds:
        t += rng.uniform(2.0, 3.0)
        m = c + (c0 - c) * math.exp(-t / tau)
        yield t, *gases(m * rng.lognormal(0.0, noise))


@pytest.mark.parametrize("kind", ["ukf", "least-squares"])
def test_estimators_find_the_steady_state(kind):
    est = hilbo.MetabolicEstimator(kind)
    last = None
    for t, vo2, vco2 in breaths(300.0, 400.0, 42.0, 360.0, 0.1, seed=1):
        u = est.update(t, vo2, vco2)
        assert u.accepted
        if u.estimate is not None:
            last = u.estimate
    mean, variance = last
    assert mean == pytest.approx(400.0, rel=0.05)
    assert 0 < variance < 400.0
    assert abs(mean - 400.0) < 4 * math.sqrt(variance)
    assert est.estimate.mean == mean


def test_scalar_kf_needs_its_prior_and_noise():
    with pytest.raises(ValueError, match="kf: missing argument"):
        hilbo.MetabolicEstimator("kf", prior_mean=1.0)
    kf = hilbo.MetabolicEstimator(
        "kf", prior_mean=350.0, prior_variance=900.0, measurement_variance=400.0, process_variance=0.0
    )
    u = kf.update(1.0, *gases(360.0))
    # One Kalman step from N(350, 900) with P_w = 400: the textbook update.
    gain = 900.0 / (900.0 + 400.0)
    assert u.mean == pytest.approx(350.0 + gain * (u.power - 350.0), rel=1e-12)
    assert u.variance == pytest.approx((1 - gain) * 900.0, rel=1e-12)


def test_rejections_carry_their_reason():
    est = hilbo.MetabolicEstimator()
    assert est.update(1.0, 1000.0, 800.0).accepted
    cases = [
        ((1.0, 1000.0, 800.0), "duplicate_time"),
        ((0.5, 1000.0, 800.0), "time_backwards"),
        ((2.0, 50.0, 40.0), "vo2_out_of_range"),
        ((2.0, 1000.0, 5000.0), "vco2_out_of_range"),
        ((2.0, 1000.0, 300.0), "rer_out_of_range"),
        ((math.nan, 1000.0, 800.0), "non_finite"),
    ]
    for args, reason in cases:
        u = est.update(*args)
        assert not u.accepted and u.reason == reason and u.estimate is None
    assert est.rejections == {r: 1 for _, r in cases}
    assert est.accepted == 1
    est.reset(previous=(330.0, 25.0))
    assert est.rejections == {} and est.accepted == 0


def test_least_squares_waits_for_enough_breaths():
    est = hilbo.MetabolicEstimator("least-squares", tau_s=30.0)
    u = est.update(1.0, *gases(350.0))
    assert u.accepted and u.estimate is None and u.mean is None


def test_bad_settings_and_input_name_the_argument():
    with pytest.raises(ValueError, match="kind: unknown estimator `magic`"):
        hilbo.MetabolicEstimator("magic")
    with pytest.raises(ValueError, match="unknown argument `tau`"):
        hilbo.MetabolicEstimator("ukf", tau=4.0)
    with pytest.raises(ValueError, match="tau_s"):
        hilbo.MetabolicEstimator("ukf", tau_s=-4.0)
    with pytest.raises(ValueError, match="energy: unknown energy equation"):
        hilbo.MetabolicEstimator(energy="kleiber")
    with pytest.raises(ValueError, match="time_s must be >= 0"):
        hilbo.MetabolicEstimator().update(-1.0, 1000.0, 800.0)
    est = hilbo.MetabolicEstimator(breath_filter={"vo2_range_ml_min": [500.0, 2000.0]})
    assert est.update(1.0, 400.0, 340.0).reason == "vo2_out_of_range"
