#!/usr/bin/env python3
"""Side-by-side timing of hilbo against Python peers on the same data.

Peers (installed in a virtual environment outside the repository, see
README.md beside this file):

* BoTorch: ``SingleTaskGP`` with ``train_Yvar`` (fixed per-point noise),
  ``fit_gpytorch_mll``, ``optimize_acqf`` on ``LogExpectedImprovement`` with
  10 restarts and 512 raw samples;
* scikit-optimize: ``Optimizer`` with a GP, EI and ``lbfgs``; tell + ask;
* BoTorch fully Bayesian: ``SaasFullyBayesianSingleTaskGP`` with NUTS,
  ``qLogExpectedImprovement`` (``--fully-bayesian``).

The data sets are noisy Hartmann-6 samples (noise std 0.38) kept under
``data/`` so that the Rust benchmarks read the very same numbers. hilbo's
figures are read from criterion's output (``target/criterion``) after
``cargo bench -p hilbo-core --features parallel --bench proposal`` (and ``--bench mcmc``).

Usage::

    python bench/peers/peers.py gen-data          # (re)write data/*.csv
    python bench/peers/peers.py run [--repeats 5] [--sizes 10,25,50,100,250]
    python bench/peers/peers.py run --fully-bayesian --sizes 50
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import pathlib
import statistics
import sys
import time
import warnings

HERE = pathlib.Path(__file__).resolve().parent
DATA = HERE / "data"
ROOT = HERE.parent.parent
SIZES = [10, 25, 50, 100, 250]
NOISE_STD = 0.38
DIM = 6

A = [[10, 3, 17, 3.5, 1.7, 8], [0.05, 10, 17, 0.1, 8, 14],
     [3, 3.5, 1.7, 10, 17, 8], [17, 8, 0.05, 10, 0.1, 14]]
P = [[1312, 1696, 5569, 124, 8283, 5886], [2329, 4135, 8307, 3736, 1004, 9991],
     [2348, 1451, 3522, 2883, 3047, 6650], [4047, 8828, 8732, 5743, 1091, 381]]
ALPHA = [1.0, 1.2, 3.0, 3.2]


def hartmann6(x):
    total = 0.0
    for i in range(4):
        inner = sum(A[i][j] * (x[j] - 1e-4 * P[i][j]) ** 2 for j in range(DIM))
        total -= ALPHA[i] * math.exp(-inner)
    return total


def data_path(n: int) -> pathlib.Path:
    return DATA / f"hartmann6_n{n}.csv"


def gen_data(_args) -> None:
    import numpy as np

    DATA.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(20180501)
    for n in SIZES:
        x = rng.random((n, DIM))
        y = np.array([hartmann6(row) for row in x]) + NOISE_STD * rng.standard_normal(n)
        with data_path(n).open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([f"x{j + 1}" for j in range(DIM)] + ["mean", "variance"])
            for row, yi in zip(x, y):
                w.writerow([repr(float(v)) for v in row] + [repr(float(yi)), repr(NOISE_STD**2)])
        print(f"wrote {data_path(n)}")


def load(n: int):
    import numpy as np

    rows = list(csv.reader(data_path(n).open()))[1:]
    arr = np.array([[float(v) for v in r] for r in rows])
    return arr[:, :DIM], arr[:, DIM], arr[:, DIM + 1]


def time_it(fn, repeats: int) -> float:
    fn()  # warm-up (imports, JIT caches)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples)


def botorch_proposal(x, y, yvar):
    import torch
    from botorch.acquisition import LogExpectedImprovement
    from botorch.fit import fit_gpytorch_mll
    from botorch.models import SingleTaskGP
    from botorch.optim import optimize_acqf
    from gpytorch.mlls import ExactMarginalLogLikelihood

    tx = torch.tensor(x, dtype=torch.float64)
    ty = torch.tensor(y, dtype=torch.float64).unsqueeze(-1)
    tv = torch.tensor(yvar, dtype=torch.float64).unsqueeze(-1)
    bounds = torch.stack([torch.zeros(DIM, dtype=torch.float64), torch.ones(DIM, dtype=torch.float64)])

    def run():
        model = SingleTaskGP(tx, ty, train_Yvar=tv)
        fit_gpytorch_mll(ExactMarginalLogLikelihood(model.likelihood, model))
        with torch.no_grad():
            best = model.posterior(tx).mean.min()
        acq = LogExpectedImprovement(model, best_f=best, maximize=False)
        optimize_acqf(acq, bounds=bounds, q=1, num_restarts=10, raw_samples=512)

    return run


def botorch_fully_bayesian(x, y, yvar):
    import torch
    from botorch.acquisition.logei import qLogExpectedImprovement
    from botorch.fit import fit_fully_bayesian_model_nuts
    from botorch.models.fully_bayesian import SaasFullyBayesianSingleTaskGP
    from botorch.optim import optimize_acqf

    tx = torch.tensor(x, dtype=torch.float64)
    ty = torch.tensor(y, dtype=torch.float64).unsqueeze(-1)
    tv = torch.tensor(yvar, dtype=torch.float64).unsqueeze(-1)
    bounds = torch.stack([torch.zeros(DIM, dtype=torch.float64), torch.ones(DIM, dtype=torch.float64)])

    def run():
        model = SaasFullyBayesianSingleTaskGP(tx, ty, train_Yvar=tv)
        # 32 kept samples, as hilbo's fully Bayesian benchmark.
        fit_fully_bayesian_model_nuts(model, warmup_steps=256, num_samples=256, thinning=8, disable_progbar=True)
        with torch.no_grad():
            best = model.posterior(tx).mean.mean(dim=0).min()
        acq = qLogExpectedImprovement(model, best_f=-best)
        optimize_acqf(acq, bounds=bounds, q=1, num_restarts=10, raw_samples=512)

    return run


def skopt_proposal(x, y, _yvar):
    from skopt import Optimizer

    xs = [list(map(float, r)) for r in x]
    ys = [float(v) for v in y]

    def run():
        opt = Optimizer([(0.0, 1.0)] * DIM, base_estimator="GP", acq_func="EI",
                        acq_optimizer="lbfgs", n_initial_points=1, random_state=0)
        opt.tell(xs, ys)
        opt.ask()

    return run


def criterion_median(group: str, n: int) -> float | None:
    path = ROOT / "target" / "criterion" / group / str(n) / "new" / "estimates.json"
    if not path.exists():
        return None
    est = json.loads(path.read_text())
    return est["median"]["point_estimate"] * 1e-9


def fmt(sec: float | None) -> str:
    if sec is None:
        return "n/a"
    return f"{sec * 1e3:.1f} ms" if sec < 10 else f"{sec:.1f} s"


def ratio(a: float | None, b: float | None) -> str:
    return "n/a" if a is None or b is None else f"{b / a:.0f}x"


def run(args) -> None:
    warnings.filterwarnings("ignore")
    sizes = [int(s) for s in args.sizes.split(",")]
    if args.fully_bayesian:
        print("| n | hilbo MCMC (median) | BoTorch SAAS+NUTS (median) | speed-up |")
        print("|---|---|---|---|")
        for n in sizes:
            x, y, v = load(n)
            peer = time_it(botorch_fully_bayesian(x, y, v), max(1, args.repeats // 2))
            mine = criterion_median("mcmc_proposal", n)
            print(f"| {n} | {fmt(mine)} | {fmt(peer)} | {ratio(mine, peer)} |", flush=True)
        return
    print("| n | hilbo (median) | BoTorch (median) | scikit-optimize (median) | vs BoTorch | vs skopt |")
    print("|---|---|---|---|---|---|")
    for n in sizes:
        x, y, v = load(n)
        bt = time_it(botorch_proposal(x, y, v), args.repeats)
        sk = time_it(skopt_proposal(x, y, v), args.repeats)
        mine = criterion_median("proposal", n)
        print(f"| {n} | {fmt(mine)} | {fmt(bt)} | {fmt(sk)} | {ratio(mine, bt)} | {ratio(mine, sk)} |", flush=True)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("gen-data").set_defaults(func=gen_data)
    r = sub.add_parser("run")
    r.add_argument("--repeats", type=int, default=5)
    r.add_argument("--sizes", default=",".join(map(str, SIZES)))
    r.add_argument("--fully-bayesian", action="store_true")
    r.set_defaults(func=run)
    args = p.parse_args()
    args.func(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
