"""The stopping rules: decisions, statistics, adaptive thresholds, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

import hilbo


def test_fixed_window_stops_at_its_length():
    rule = hilbo.FixedWindow(3)
    assert isinstance(rule, hilbo.StoppingRule) and rule.kind == "fixed"
    decisions = [rule.decide((1.0, 1.0), (0.0, 1.0)) for _ in range(3)]
    assert [d.verdict for d in decisions] == ["continue", "continue", "stop"]
    assert decisions[-1].reason == "max_breaths" and decisions[-1].statistic == 3
    with pytest.raises(RuntimeError, match="call start_evaluation"):
        rule.decide((1.0, 1.0), (0.0, 1.0))
    rule.start_evaluation()
    assert rule.step == 0 and not rule.decide((1.0, 1.0), (0.0, 1.0)).stop


def test_sigma_offset_statistic_and_stop():
    rule = hilbo.SigmaOffset(45, 0.5)
    incumbent = hilbo.Estimate(300.0, 25.0)
    d = rule.decide(hilbo.Estimate(302.0, 75.0), incumbent)
    assert d.kind == "standardized_difference"
    assert d.statistic == pytest.approx(2.0 / math.sqrt(100.0))
    assert not d.stop and not d.crossed and d.threshold == 0.5
    d = rule.decide((310.0, 75.0), incumbent)
    assert d.statistic == pytest.approx(1.0) and d.stop and d.reason == "threshold"
    assert d.step == 2


def test_with_the_model_the_rule_decides_on_the_fused_estimate():
    incumbent = (300.0, 16.0)
    few = (340.0, 400.0)  # a few breaths: 40 W worse, sd 20 W
    sharp = (300.0, 25.0)  # the model knows the setting to 5 W
    # The fused estimate: precisions add.
    v = 1.0 / (1.0 / 400.0 + 1.0 / 25.0)
    m = v * (340.0 / 400.0 + 300.0 / 25.0)
    d = hilbo.SigmaOffset(45, 0.5).decide(few, incumbent, model=sharp)
    assert d.statistic == pytest.approx((m - 300.0) / math.sqrt(v + 16.0))
    assert not d.stop
    assert hilbo.SigmaOffset(45, 0.5).decide(few, incumbent).stop
    # A vague prediction leaves the decision to the breaths.
    vague = hilbo.SigmaOffset(45, 0.5).decide(few, incumbent, model=(300.0, 1e12))
    assert vague.stop
    with pytest.raises(ValueError, match="model"):
        hilbo.SigmaOffset(45, 0.5).decide(few, incumbent, model=(300.0, -1.0))


def test_min_measurements_hold_the_stop_back():
    rule = hilbo.SigmaOffset(10, 0.5, min_measurements=3)
    d = [rule.decide((400.0, 1.0), (300.0, 1.0)) for _ in range(3)]
    assert [x.crossed for x in d] == [True, True, True]
    assert [x.stop for x in d] == [False, False, True]


def test_gittins_rule():
    rule = hilbo.Gittins(10, success_threshold=0.5)
    assert rule.config["rule"] == "gittins" and rule.config["min_successes"] == 5
    step = 0
    incumbent = (300.0, 25.0)
    while True:
        step += 1
        d = rule.decide((340.0, 100.0 / step), incumbent)
        assert d.kind == "gittins_index" and 0.0 <= d.statistic <= 1.0
        assert d.probability_of_improvement is not None
        if d.stop:
            break
    assert step < 10 and d.reason == "threshold"
    # The index of the state after one failure from a uniform prior at 1 - 1/N.
    first = hilbo.Gittins(10).decide((340.0, 100.0), incumbent)
    assert first.statistic == pytest.approx(hilbo.gittins_index(1, 2, 0.9), abs=2e-6)


def test_adaptive_thresholds_keep_the_class():
    rng = np.random.default_rng(0)
    n = 6
    means = 300 + rng.normal(0, 5, size=(4, n))
    variances = np.linspace(100, 10, n)[None, :].repeat(4, axis=0)
    offset = hilbo.SigmaOffset(n, 0.5).adapt(means, variances, window=1)
    assert isinstance(offset, hilbo.SigmaOffset)
    assert len(offset.config["offset"]) == n
    gittins = hilbo.Gittins(n).adapt(means, variances, window=1)
    assert isinstance(gittins, hilbo.Gittins)
    assert len(gittins.config["index_threshold"]) == n
    with pytest.raises(ValueError, match="one value per measurement|expected 6"):
        hilbo.SigmaOffset(n, 0.5).adapt(means[:, :3], variances[:, :3])


def test_per_step_offsets_and_errors():
    rule = hilbo.SigmaOffset(3, [2.0, 1.0, 0.0])
    assert [rule.decide((301.0, 0.5), (300.0, 0.5)).stop for _ in range(2)] == [False, False]
    with pytest.raises(ValueError, match="per-step thresholds need one value per measurement"):
        hilbo.SigmaOffset(3, [1.0, 2.0])
    with pytest.raises(ValueError, match="min_measurements must be in 1..=3"):
        hilbo.SigmaOffset(3, 0.5, min_measurements=4)
    with pytest.raises(ValueError, match="success threshold T must be in"):
        hilbo.Gittins(10, success_threshold=1.5)
    with pytest.raises(ValueError, match="give either index_threshold"):
        hilbo.Gittins(10, index_threshold=0.3, min_successes=2)
    with pytest.raises(ValueError, match="incumbent: .*variance"):
        hilbo.FixedWindow(2).decide((1.0, 1.0), (0.0, -1.0))
    with pytest.raises(TypeError, match="estimate: expected a hilbo.Estimate"):
        hilbo.FixedWindow(2).decide("x", (0.0, 1.0))
