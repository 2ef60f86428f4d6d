"""Published and closed-form reference values, the same as the Rust tests'."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import hilbo


def test_brockway_power():
    # DESIGN.md 5: VO2 = 1000, VCO2 = 800 mL/min gives 336.47 W.
    est = hilbo.MetabolicEstimator()
    assert est.power(1000.0, 800.0) == pytest.approx(336.47, abs=0.005)
    u = est.update(0.0, 1000.0, 800.0)
    assert u.accepted and u.reason is None
    assert u.power == pytest.approx((16.58 * 1000 + 4.51 * 800) / 60, rel=1e-12)
    per_kg = hilbo.MetabolicEstimator(body_mass_kg=70.0)
    assert per_kg.unit == "W/kg"
    assert per_kg.power(1000.0, 800.0) == pytest.approx(336.47 / 70.0, abs=1e-4)


# Gittins and Jones (1979), Bernoulli bandit, uniform prior, discount 0.9
# (crates/hilbo-core/src/stopping/gittins.rs, `published_values`).
GITTINS_09 = [
    (1, 1, 0.7029),
    (2, 1, 0.8001),
    (3, 1, 0.8452),
    (1, 2, 0.5001),
    (2, 2, 0.6346),
    (1, 3, 0.3796),
    (3, 3, 0.6010),
]


@pytest.mark.parametrize("alpha,beta,index", GITTINS_09)
def test_gittins_table_values(alpha, beta, index):
    assert hilbo.gittins_index(alpha, beta, 0.9) == pytest.approx(index, abs=1e-4)


def test_gittins_discount_099():
    assert hilbo.gittins_index(1, 1, 0.99) == pytest.approx(0.8699, abs=1e-4)


def test_gittins_bad_input_names_the_argument():
    with pytest.raises(ValueError, match="discount"):
        hilbo.gittins_index(1, 1, 1.5)
    with pytest.raises(ValueError, match="alpha|prior"):
        hilbo.gittins_index(-1, 1, 0.9)


# Eight evaluations and four points of crates/hilbo/tests/cli/posterior.rs, with
# scikit-learn's posterior under fixed hyperparameters (lengthscales 60 N and
# 12 % in raw units, signal variance 4, mean 10).
HISTORY = [
    (120, 5, 11.2, 0.1),
    (150, 30, 9.8, 0.2),
    (180, 12.5, 10.5, 0.05),
    (210, 38, 12.9, 0.3),
    (240, 20, 8.7, 0.1),
    (270, 2, 11.9, 0.15),
    (290, 27.5, 10.1, 0.25),
    (165, 22, 9.3, 0.08),
]
AT = np.array([[135, 10], [200, 25], [260, 15], [300, 40]], dtype=float)
SKLEARN = {
    ("matern52", 0.0): (
        [10.930684422800276, 9.491668410222438, 9.480056641170862, 10.795666338365757],
        [0.7545156589738302, 0.975822593360716, 1.0898919078684253, 2.9153882597713965],
    ),
    ("matern32", 0.05): (
        [10.858176520844586, 9.5920518386495, 9.563472903738791, 10.658650679403065],
        [1.09309276639163, 1.349010271729406, 1.443164302139572, 3.100573071507224],
    ),
    ("se", 0.0): (
        [10.997350708548934, 9.37041560723151, 9.38004316944301, 11.256886860598565],
        [0.32472623446631665, 0.4083322759603795, 0.5538628793821156, 2.389428321817718],
    ),
}


def fixed(space, rows, kernel, lengthscales, signal_variance, mean, noise):
    """An optimiser on ``rows`` with the given hyperparameters (no refit)."""
    opt = hilbo.Optimizer(space, kernel=kernel, refit_every=10_000)
    for *x, m, v in rows:
        opt.tell(x, m, v)
    state = json.loads(opt.to_json())
    state["hyperparameters"] = {
        "kernel": kernel,
        "lengthscales": list(lengthscales),
        "signal_variance": signal_variance,
        "mean": mean,
        "noise_variance": noise,
    }
    state["fitted_on"] = len(rows)
    state["refits"] = 1
    return hilbo.Optimizer.from_json(json.dumps(state))


@pytest.mark.parametrize("kernel,noise", list(SKLEARN))
def test_posterior_matches_scikit_learn(kernel, noise):
    space = hilbo.Space({"x1": (100.0, 300.0), "x2": (0.0, 40.0)})
    # The optimiser's lengthscales are in unit-cube units: 60 / 200, 12 / 40.
    opt = fixed(space, HISTORY, kernel, [0.3, 0.3], 4.0, 10.0, noise)
    means, variances = opt.posterior(AT)
    ref_m, ref_v = SKLEARN[(kernel, noise)]
    np.testing.assert_allclose(means, ref_m, rtol=1e-6)
    np.testing.assert_allclose(variances, ref_v, rtol=1e-6)


def test_posterior_on_two_points_in_closed_form():
    # Squared exponential, two observations: mu(x) = m + k^T (K + S)^-1 (y - m),
    # var(x) = s2 - k^T (K + S)^-1 k, solved by hand for a 2 x 2 system.
    s2, ell, m = 2.0, 0.25, 1.0
    xs, ys, vs = [0.2, 0.7], [3.0, -1.0], [0.1, 0.4]
    opt = fixed(
        hilbo.Space([(0.0, 1.0)]),
        [(x, y, v) for x, y, v in zip(xs, ys, vs)],
        "se",
        [ell],
        s2,
        m,
        0.0,
    )

    def k(a, b):
        return s2 * math.exp(-((a - b) ** 2) / (2 * ell**2))

    a, b, d = k(0.2, 0.2) + vs[0], k(0.2, 0.7), k(0.7, 0.7) + vs[1]
    det = a * d - b * b
    r = [ys[0] - m, ys[1] - m]
    alpha = [(d * r[0] - b * r[1]) / det, (a * r[1] - b * r[0]) / det]
    X = np.array([[0.0], [0.2], [0.45], [1.0]])
    means, variances = opt.posterior(X)
    for i, x in enumerate(X[:, 0]):
        kx = [k(x, 0.2), k(x, 0.7)]
        mu = m + kx[0] * alpha[0] + kx[1] * alpha[1]
        quad = (d * kx[0] ** 2 - 2 * b * kx[0] * kx[1] + a * kx[1] ** 2) / det
        assert means[i] == pytest.approx(mu, rel=1e-10)
        assert variances[i] == pytest.approx(s2 - quad, rel=1e-9)
    assert means.dtype == np.float64 and means.shape == (4,)
