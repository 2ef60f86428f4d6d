"""The ask/tell optimiser: a benchmark loop, saved state, arrays and errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import hilbo

BRANIN_MIN = 0.397887


def branin(x) -> float:
    x1, x2 = float(x[0]), float(x[1])
    b, c = 5.1 / (4 * math.pi**2), 5 / math.pi
    return (x2 - b * x1**2 + c * x1 - 6) ** 2 + 10 * (1 - 1 / (8 * math.pi)) * math.cos(x1) + 10


BRANIN = hilbo.Space({"x1": (-5.0, 10.0), "x2": (0.0, 15.0)})


def told(n: int, seed: int = 0) -> hilbo.Optimizer:
    opt = hilbo.Optimizer(BRANIN, seed=seed)
    for x in BRANIN.sobol(n, seed=seed):
        opt.tell(x, branin(x), 1e-4)
    return opt


def test_ask_tell_loop_gets_near_the_branin_minimum():
    opt = told(8)
    for _ in range(27):
        x = opt.ask()
        assert BRANIN.contains(x)
        opt.tell(x, branin(x), 1e-4)
    best = opt.best()
    assert len(opt) == 35
    assert branin(best.x) < BRANIN_MIN + 0.05, best
    assert best.mean == pytest.approx(branin(best.x), abs=0.05)
    details = opt.last_proposal
    assert details["method"] == "map" and details["observations"] == 34


def test_a_restored_optimizer_proposes_the_same_point():
    opt = told(10)
    saved = opt.to_json()
    first = opt.ask()
    again = hilbo.Optimizer.from_json(saved).ask()
    assert np.array_equal(first, again)
    # After a fit: the state carries the hyperparameters, and the next
    # proposal after one more evaluation is the same too.
    opt.tell(first, branin(first), 1e-4)
    saved = opt.to_json()
    restored = hilbo.Optimizer.from_json(saved)
    assert np.array_equal(opt.ask(), restored.ask())
    state = json.loads(saved)
    assert set(state) == {"space", "params", "observations", "hyperparameters", "fitted_on", "refits"}
    assert state["observations"][0] == {
        "x": list(BRANIN.sobol(10)[0]),
        "mean": branin(BRANIN.sobol(10)[0]),
        "variance": 1e-4,
    }


def test_posterior_shapes_and_a_single_point():
    opt = told(6)
    X = BRANIN.sobol(5, seed=3)
    means, variances = opt.posterior(X)
    assert means.shape == variances.shape == (5,)
    assert (variances >= 0).all()
    m1, v1 = opt.posterior(X[2])
    assert m1.shape == (1,) and m1[0] == means[2] and v1[0] == variances[2]
    # Fortran order and integer dtypes are accepted.
    m2, _ = opt.posterior(np.asfortranarray(X))
    assert np.array_equal(m2, means)
    Xs, ys, vs = opt.observations
    assert Xs.shape == (6, 2) and ys.shape == vs.shape == (6,)
    assert opt.hyperparameters["kernel"] == "matern52"


def test_seeds_kernels_and_options():
    assert not np.array_equal(told(8, seed=0).ask(), told(8, seed=1).ask())
    opt = hilbo.Optimizer(BRANIN, kernel="se", noise_scale=2.0, candidates=256)
    assert opt.options["kernel"] == "se" and opt.options["noise_scale"] == 2.0
    for x in BRANIN.sobol(6):
        opt.tell(x, branin(x), 1e-4)
    assert BRANIN.contains(opt.ask())


def test_the_bowl_mean_function_is_an_option():
    # Branin rises steeply towards two faces of its box: the bowl's weight
    # is positive, so the posterior differs from the constant-mean model's.
    bowl = hilbo.Optimizer(BRANIN, mean="bowl")
    constant = hilbo.Optimizer(BRANIN)
    assert bowl.options["mean"] == "bowl" and constant.options["mean"] == "constant"
    for x in BRANIN.sobol(8):
        bowl.tell(x, branin(x), 1e-4)
        constant.tell(x, branin(x), 1e-4)
    x = bowl.ask()
    assert BRANIN.contains(x)
    corner = np.array([[-5.0, 0.0]])
    assert not np.array_equal(bowl.posterior(corner)[0], constant.posterior(corner)[0])
    with pytest.raises(ValueError, match="mean"):
        hilbo.Optimizer(BRANIN, mean="round")
    with pytest.raises(ValueError, match="bowl.*MAP"):
        hilbo.Optimizer(BRANIN, mean="bowl", mcmc=True)


def test_mcmc_proposals():
    opt = hilbo.Optimizer(BRANIN, mcmc={"samples": 4, "burn_in": 8})
    assert opt.mcmc
    for x in BRANIN.sobol(8):
        opt.tell(x, branin(x), 1e-4)
    x = opt.ask()
    assert BRANIN.contains(x)
    assert opt.last_proposal["method"] == "fully_bayesian"
    assert opt.last_proposal["samples"] == 4


def test_errors_name_the_argument():
    with pytest.raises(ValueError, match="lower .* must be less than upper"):
        hilbo.Space({"a": (1.0, 0.0)})
    with pytest.raises(ValueError, match="kernel"):
        hilbo.Optimizer(BRANIN, kernel="cubic")
    with pytest.raises(ValueError, match="unknown argument `candidatez`"):
        hilbo.Optimizer(BRANIN, candidatez=10)
    with pytest.raises(ValueError, match="noise_scale"):
        hilbo.Optimizer(BRANIN, noise_scale=-1.0)
    with pytest.raises(ValueError, match="samples"):
        hilbo.Optimizer(BRANIN, mcmc={"samples": 0})
    opt = hilbo.Optimizer(BRANIN)
    with pytest.raises(RuntimeError, match="no observations yet"):
        opt.ask()
    with pytest.raises(ValueError, match="observed variance must be finite and >= 0, got -1"):
        opt.tell([0.0, 0.0], 1.0, -1.0)
    with pytest.raises(ValueError, match="point has 3 coordinates, the space has 2 parameters"):
        opt.tell([0.0, 0.0, 0.0], 1.0, 0.1)
    with pytest.raises(ValueError, match="outside|bounds|not in the parameter space"):
        opt.tell([20.0, 0.0], 1.0, 0.1)
    with pytest.raises(TypeError, match="x: expected a one-dimensional array"):
        opt.tell("abc", 1.0, 0.1)
    with pytest.raises(ValueError, match="X: expected 2 columns"):
        told(4).posterior(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="not a saved optimizer state"):
        hilbo.Optimizer.from_json("{}")


def test_space_helpers():
    space = hilbo.Space({"peak_force": (100, 300), "onset": (0, 40)}, units={"peak_force": "N"})
    assert space.names == ["peak_force", "onset"] and space.units == ["N", None]
    assert np.array_equal(space.bounds, [[100, 300], [0, 40]])
    pts = space.sobol(16, seed=2)
    assert pts.shape == (16, 2)
    assert all(space.contains(p) for p in pts)
    assert not space.contains([50.0, 10.0])
    toml = '[[parameter]]\nname = "a"\nlower = 0.0\nupper = 2.0\n'
    assert hilbo.Space.from_toml(toml).names == ["a"]
    assert len(hilbo.Space([(0, 1)] * 3)) == 3


def test_the_gil_is_released_while_a_proposal_runs():
    import threading
    import time

    opt = hilbo.Optimizer(BRANIN, mcmc={"samples": 16})
    for x in BRANIN.sobol(24):
        opt.tell(x, branin(x), 1e-4)
    span = {}

    def propose():
        span["start"] = time.perf_counter()
        opt.ask()
        span["end"] = time.perf_counter()

    worker = threading.Thread(target=propose)
    ticks = []
    worker.start()
    while worker.is_alive():
        ticks.append(time.perf_counter())
    worker.join()
    start, end = span["start"], span["end"]
    if end - start < 0.05:
        pytest.skip(f"the proposal took {end - start:.3f} s, too short to tell")
    # This thread kept running Python code during the middle of the call.
    inside = [t for t in ticks if start + 0.02 < t < end - 0.02]
    assert len(inside) > 100, (len(inside), end - start)
