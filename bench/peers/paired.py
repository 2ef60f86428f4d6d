"""Paired reference loop: BoTorch on the very trials `hilbo simulate` ran.

`hilbo simulate ... --dump-trials DIR` writes one JSON file per trial
(`hilbo_sim::simulate::TrialDump`): the benchmark function, the scalar Kalman
filter, the 8 exploration points, one standard-normal draw per measurement of
the budget, the stopping rule with its per-step thresholds and Gittins index
table, and hilbo's own result. This script runs a BoTorch loop with the same
protocol on those inputs, so every comparison is paired per trial:

- exploration: point i is measured at measurements i N .. (i + 1) N;
- every evaluation restarts the scalar Kalman filter (P_x = (mean, var),
  P_v = var / 100, P_w as dumped); measurement k of the trial (0-based, over
  the whole trial) observes f(x) + noise_std * noise[k];
- model: SingleTaskGP(train_X, train_Y, train_Yvar = filter variance) with
  Normalize(d, bounds) and Standardize(1) and BoTorch's default priors and
  kernel, refitted (fit_gpytorch_mll) after every evaluation, warm-started
  from the previous fit's kernel and mean;
- incumbent: the observed point of lowest posterior mean; its posterior
  N(mu*, sigma*^2) (no observation noise) is what the rule compares with, and
  its true value gives the regret;
- proposal: LogExpectedImprovement(best_f = that lowest posterior mean,
  maximize = False), optimize_acqf with 5 restarts and 256 raw samples;
- stopping: the dumped rule, exactly (see `RuleTable` in simulate.rs);
- the trial ends after `budget` measurements; an evaluation cut off by the
  budget is told as it stands; regret y = (f(x_inc) - f*) / (f(x_0) - f*)
  with x_0 the incumbent right after exploration.

Usage:

    python paired.py run --out RESULTS DUMPDIR [DUMPDIR ...] [--trials 0:30]
    python paired.py table RESULTS DUMPDIR [DUMPDIR ...]
    python paired.py check DUMPDIR [DUMPDIR ...]
    python paired.py hilbo OUT_A OUT_B

`hilbo` needs no BoTorch: it pairs two `hilbo simulate --out` folders of
the same trials (the same function, rule, seed and trial count, two
configurations of hilbo) by their trials.csv and prints B - A with the
same intervals as `table`.

`run` interleaves trials across the dump folders (trial 0 of every folder,
then trial 1, ...), skips trials whose result file already exists and writes
RESULTS/<cell>/trial_NNNN.json (`cell`: the
configuration id without hilbo's model options), so it can be stopped and resumed and the table
reprinted at any time. `table` prints, per folder, hilbo's and BoTorch's
final regret (mean / median, share of trials above 1) on the trials both
have, and the paired difference hilbo - BoTorch with a 95 % t-interval and a
95 % percentile bootstrap interval of the mean difference; `table --regret
design` normalises both loops of a trial by the same gap (the best
exploration point's) and `--regret absolute` prints f(x_T) - f*. `check` verifies
this script's benchmark functions against the dumped values and its rules
against hand-made cases.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import random
import statistics
import sys
import time
import warnings

PI = math.pi

HARTMANN_ALPHA = [1.0, 1.2, 3.0, 3.2]
HARTMANN_A = [
    [10.0, 3.0, 17.0, 3.5, 1.7, 8.0],
    [0.05, 10.0, 17.0, 0.1, 8.0, 14.0],
    [3.0, 3.5, 1.7, 10.0, 17.0, 8.0],
    [17.0, 8.0, 0.05, 10.0, 0.1, 14.0],
]
HARTMANN_P = [
    [0.1312, 0.1696, 0.5569, 0.0124, 0.8283, 0.5886],
    [0.2329, 0.4135, 0.8307, 0.3736, 0.1004, 0.9991],
    [0.2348, 0.1451, 0.3522, 0.2883, 0.3047, 0.6650],
    [0.4047, 0.8828, 0.8732, 0.5743, 0.1091, 0.0381],
]


def hartmann6(x):
    total = 0.0
    for i in range(4):
        inner = sum(HARTMANN_A[i][j] * (x[j] - HARTMANN_P[i][j]) ** 2 for j in range(6))
        total += HARTMANN_ALPHA[i] * math.exp(-inner)
    return -total


def ackley(x):
    a, b, c = 20.0, 0.2, 2.0 * PI
    d = len(x)
    sq = sum(v * v for v in x)
    cs = sum(math.cos(c * v) for v in x)
    return -a * math.exp(-b * math.sqrt(sq / d)) - math.exp(cs / d) + a + math.e


def levy(x):
    def w(v):
        return 1.0 + (v - 1.0) / 4.0

    w1, wd = w(x[0]), w(x[-1])
    total = math.sin(PI * w1) ** 2
    for xi in x[:-1]:
        wi = w(xi)
        total += (wi - 1.0) ** 2 * (1.0 + 10.0 * math.sin(PI * wi + 1.0) ** 2)
    return total + (wd - 1.0) ** 2 * (1.0 + math.sin(2.0 * PI * wd) ** 2)


def branin(x):
    x1, x2 = x
    b = 5.1 / (4.0 * PI * PI)
    c = 5.0 / PI
    t = 1.0 / (8.0 * PI)
    return (x2 - b * x1 * x1 + c * x1 - 6.0) ** 2 + 10.0 * (1.0 - t) * math.cos(x1) + 10.0


FUNCTIONS = {"hartmann6": hartmann6, "ackley": ackley, "levy": levy, "branin": branin}


class Kalman:
    """The scalar filter of `hilbo_core::estimate::kalman`, step for step."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.reset()

    def reset(self):
        self.mean = self.cfg["prior_mean"]
        self.var = self.cfg["prior_variance"]

    def update(self, z):
        prior = self.var + self.cfg["process_variance"]
        s = prior + self.cfg["measurement_variance"]
        k = prior / s
        self.mean += k * (z - self.mean)
        self.var = (1.0 - k) * prior
        return self.mean, self.var


def standardized_difference(mu, var, mu_inc, var_inc):
    diff = mu - mu_inc
    v = var + var_inc
    if v > 0.0:
        return diff / math.sqrt(v)
    if diff > 0.0:
        return math.inf
    if diff < 0.0:
        return -math.inf
    return 0.0


def norm_cdf(z):
    if math.isinf(z):
        return 1.0 if z > 0 else 0.0
    return 0.5 * math.erfc(-z / math.sqrt(2.0))


class Rule:
    """The dumped stopping rule (`RuleTable` in hilbo_sim::simulate)."""

    def __init__(self, table):
        self.t = table
        self.kind = table["kind"]
        self.n = table["max_measurements"]
        self.m = table["min_measurements"]

    def start(self):
        self.s = 0
        self.f = 0

    def stop(self, step, mu, var, mu_inc, var_inc):
        """Whether to stop after measurement `step` (1-based)."""
        crossed = False
        if self.kind == "offset":
            z = standardized_difference(mu, var, mu_inc, var_inc)
            crossed = z > self.t["offset"][step - 1]
        elif self.kind == "gittins":
            pi = norm_cdf(-standardized_difference(mu, var, mu_inc, var_inc))
            thr = self.t["success_threshold"]
            if thr == 0.0 or pi > thr:
                self.s += 1
            else:
                self.f += 1
            index = self.t["gittins_index"][self.s][self.f]
            crossed = index <= self.t["index_threshold"][step - 1]
        if crossed and step >= self.m:
            return True
        return step >= self.n


class ReferenceModel:
    """The reference loop's model and proposal, for `botorch_loop` and
    `study_botorch.py`: SingleTaskGP(train_Yvar = the estimates' variances)
    with Normalize / Standardize and BoTorch's default kernel and priors,
    refitted at every `fit`, warm-started from the previous fit's kernel and
    mean; LogExpectedImprovement with best_f the lowest posterior mean at the
    observed points, optimize_acqf with 5 restarts and 256 raw samples."""

    def __init__(self, bounds):
        import torch

        self.torch = torch
        self.box = bounds
        self.bounds = torch.tensor(bounds, dtype=torch.float64).T
        self.prev = None
        self.model = None

    def fit(self, xs, ys, vs):
        """Fit to the observations; returns (index, mean, variance) of the
        observed point of lowest posterior mean (no observation noise)."""
        from botorch.fit import fit_gpytorch_mll
        from botorch.models import SingleTaskGP
        from botorch.models.transforms.input import Normalize
        from botorch.models.transforms.outcome import Standardize
        from gpytorch.mlls import ExactMarginalLogLikelihood

        torch = self.torch
        tx = torch.tensor(xs, dtype=torch.float64)
        ty = torch.tensor(ys, dtype=torch.float64).unsqueeze(-1)
        tv = torch.tensor(vs, dtype=torch.float64).unsqueeze(-1)
        model = SingleTaskGP(
            tx,
            ty,
            train_Yvar=tv,
            input_transform=Normalize(d=self.bounds.shape[1], bounds=self.bounds),
            outcome_transform=Standardize(m=1),
        )
        if self.prev is not None:
            model.covar_module.load_state_dict(self.prev[0])
            model.mean_module.load_state_dict(self.prev[1])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fit_gpytorch_mll(ExactMarginalLogLikelihood(model.likelihood, model))
        self.prev = (model.covar_module.state_dict(), model.mean_module.state_dict())
        model.eval()
        with torch.no_grad():
            post = model.posterior(tx)
            means = post.mean.squeeze(-1)
            variances = post.variance.squeeze(-1)
        self.model = model
        i = int(torch.argmin(means))
        return i, float(means[i]), float(variances[i])

    def propose(self, best_f):
        """The maximiser of log-EI below `best_f` (clipped to the box)."""
        from botorch.acquisition import LogExpectedImprovement
        from botorch.optim import optimize_acqf

        acq = LogExpectedImprovement(self.model, best_f=best_f, maximize=False)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            cand, _ = optimize_acqf(acq, bounds=self.bounds, q=1, num_restarts=5, raw_samples=256)
        x = [float(v) for v in cand.squeeze(0)]
        return [min(max(v, lo), hi) for v, (lo, hi) in zip(x, self.box)]


def botorch_loop(dump):
    """One trial of the reference loop; returns its result record."""
    import torch

    torch.manual_seed(dump["seed"] % (2**31))
    f = FUNCTIONS[dump["function"]]
    fmin = dump["minimum"]
    sd = dump["noise_std"]
    noise = dump["noise"]
    n = dump["max_measurements"]
    budget = dump["budget"]
    kf = Kalman(dump["kalman"])
    rule = Rule(dump["rule"])
    reference = ReferenceModel(dump["bounds"])

    xs, ys, vs = [], [], []
    k = 0
    for x in dump["design"]:
        fx = f(x)
        kf.reset()
        for _ in range(n):
            mu, var = kf.update(fx + sd * noise[k])
            k += 1
        xs.append(list(x))
        ys.append(mu)
        vs.append(var)

    def fit():
        return reference.fit(xs, ys, vs)

    inc, mu_inc, var_inc = fit()
    gap = f(xs[inc]) - fmin

    def regret(i):
        return (f(xs[i]) - fmin) / gap if gap > 0 else 0.0

    lengths = []
    ends = []
    y = 1.0
    used = 0
    remaining = budget - k
    while used < remaining:
        x = reference.propose(mu_inc)
        fx = f(x)
        kf.reset()
        rule.start()
        step = 0
        while True:
            step += 1
            mu, var = kf.update(fx + sd * noise[k])
            k += 1
            used += 1
            stop = rule.stop(step, mu, var, mu_inc, var_inc)
            if stop or used >= remaining:
                ends.append("rule" if stop and step < n else ("full" if step >= n else "budget"))
                break
        lengths.append(step)
        xs.append(x)
        ys.append(mu)
        vs.append(var)
        inc, mu_inc, var_inc = fit()
        y = regret(inc)
    return {
        "cell": dump["cell"],
        "trial": dump["trial"],
        "final_regret": y,
        "initial_gap": gap,
        "evaluations": len(lengths),
        "measurements_used": used,
        "lengths": lengths,
        "final_x": xs[inc],
    }


def dump_files(folder):
    return sorted(pathlib.Path(folder).glob("trial_*.json"))


def parse_range(text):
    a, b = text.split(":")
    return range(int(a), int(b))


def cmd_run(args):
    import torch

    torch.set_num_threads(args.threads)
    out = pathlib.Path(args.out)
    wanted = parse_range(args.trials)
    queue = []
    for t in wanted:
        for folder in args.dumps:
            path = pathlib.Path(folder) / f"trial_{t:04}.json"
            if path.exists():
                queue.append(path)
    start = time.time()
    for path in queue:
        dump = json.loads(path.read_text())
        target = out / dump["cell"] / path.name
        if target.exists():
            continue
        if args.max_seconds and time.time() - start > args.max_seconds:
            print("time limit reached", file=sys.stderr)
            break
        t0 = time.time()
        result = botorch_loop(dump)
        result["seconds"] = time.time() - t0
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_suffix(".tmp")
        tmp.write_text(json.dumps(result))
        tmp.rename(target)
        print(
            f"{dump['id']} trial {dump['trial']}: botorch {result['final_regret']:.4f} "
            f"({result['evaluations']} ev., {result['seconds']:.0f} s), "
            f"hilbo {dump['hilbo']['final_regret']:.4f} ({dump['hilbo']['evaluations']} ev.)",
            flush=True,
        )


def t_quantile_975(df):
    # Two-sided 95 % Student-t quantiles (df 1..30), then the normal value.
    table = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
        2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
        2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ]
    return table[df - 1] if 1 <= df <= 30 else 1.96


def paired_summary(a, b, seed=0, reps=5000):
    """Mean difference a - b with a t-interval and a bootstrap interval."""
    diffs = [x - y for x, y in zip(a, b)]
    n = len(diffs)
    mean = statistics.fmean(diffs)
    if n < 2:
        return mean, math.nan, (math.nan, math.nan)
    half = t_quantile_975(n - 1) * statistics.stdev(diffs) / math.sqrt(n)
    rng = random.Random(seed)
    boots = sorted(statistics.fmean(rng.choices(diffs, k=n)) for _ in range(reps))
    lo, hi = boots[int(0.025 * reps)], boots[int(0.975 * reps) - 1]
    return mean, half, (lo, hi)


def rescale(dump, result, kind):
    """A trial's final regret under the table's normalisation.

    - `incumbent` (the thesis's eq 3.10): (f(x_T) - f*) / (f(x_0) - f*), x_0
      the loop's own incumbent after exploration. The denominator depends on
      the loop's model: two loops that end at the same point can differ by
      orders of magnitude when one model's x_0 happens to be the best design
      point and that point is close to f*.
    - `design`: (f(x_T) - f*) / (min_i f(design_i) - f*), the same
      denominator for both loops of a trial (the best exploration point's
      gap), so a paired difference compares where the loops end.
    - `absolute`: f(x_T) - f*.
    """
    y, gap = result["final_regret"], result["initial_gap"]
    absolute = y * gap if gap > 0 else 0.0
    if kind == "incumbent":
        return y
    if kind == "absolute":
        return absolute
    best = min(dump["design_values"]) - dump["minimum"]
    return absolute / best if best > 0 else 0.0


def cmd_table(args):
    results = pathlib.Path(args.results)
    print(f"final regret, normalised by: {args.regret}")
    print(
        "| configuration | trials | hilbo mean / median (> 1) | BoTorch mean / median (> 1) "
        "| hilbo - BoTorch, mean [t 95 %] | bootstrap 95 % | hilbo / BoTorch ev. |"
    )
    print("|---|---|---|---|---|---|---|")
    for folder in args.dumps:
        hil, bot, hev, bev = [], [], [], []
        ident = None
        for path in dump_files(folder):
            dump = json.loads(path.read_text())
            ident = dump["id"]
            r = results / dump["cell"] / path.name
            if not r.exists():
                continue
            res = json.loads(r.read_text())
            hil.append(rescale(dump, dump["hilbo"], args.regret))
            bot.append(rescale(dump, res, args.regret))
            hev.append(dump["hilbo"]["evaluations"])
            bev.append(res["evaluations"])
        if not hil:
            print(f"| {ident or folder} | 0 | | | | | |")
            continue

        def fmt(v):
            above = sum(1 for x in v if x > 1.0) / len(v)
            return f"{statistics.fmean(v):.3f} / {statistics.median(v):.3f} ({above:.0%})"

        mean, half, (lo, hi) = paired_summary(hil, bot)
        print(
            f"| {ident} | {len(hil)} | {fmt(hil)} | {fmt(bot)} | {mean:+.3f} ± {half:.3f} "
            f"| [{lo:+.3f}, {hi:+.3f}] | {statistics.fmean(hev):.0f} / {statistics.fmean(bev):.0f} |"
        )


def read_trials_csv(folder):
    """`hilbo simulate --out FOLDER`'s trials.csv: {trial: final regret}."""
    lines = (pathlib.Path(folder) / "trials.csv").read_text().splitlines()
    header = lines[0].split(",")
    t, y = header.index("trial"), header.index("final_regret")
    return {int(row.split(",")[t]): float(row.split(",")[y]) for row in lines[1:] if row}


def cmd_hilbo(args):
    """Two hilbo configurations on the same trials, paired: B - A."""
    a, b = read_trials_csv(args.a), read_trials_csv(args.b)
    trials = sorted(set(a) & set(b))
    if not trials:
        sys.exit(f"{args.a} and {args.b} share no trial")
    x = [a[t] for t in trials]
    y = [b[t] for t in trials]
    mean, half, (lo, hi) = paired_summary(y, x)
    verdict = "better" if hi < 0 else ("worse" if lo > 0 else "")
    print(
        f"| {args.a} | {args.b} | {len(trials)} | {statistics.fmean(x):.3f} / {statistics.median(x):.3f} "
        f"| {statistics.fmean(y):.3f} / {statistics.median(y):.3f} | {mean:+.3f} [{lo:+.3f}, {hi:+.3f}] {verdict} |"
    )


def cmd_check(args):
    bad = 0
    for folder in args.dumps:
        for path in dump_files(folder)[:3]:
            dump = json.loads(path.read_text())
            f = FUNCTIONS[dump["function"]]
            for x, v in zip(dump["design"], dump["design_values"]):
                if abs(f(x) - v) > 1e-9 * max(1.0, abs(v)):
                    print(f"{path}: f{x} = {f(x)} here, {v} in hilbo")
                    bad += 1
            assert len(dump["noise"]) == dump["budget"]
    # Rules on hand-made cases (the same as hilbo's unit tests).
    off = Rule({"kind": "offset", "max_measurements": 10, "min_measurements": 1,
                "offset": [0.5] * 10})
    off.start()
    trace = [(10.0, 3.0), (10.8, 3.0), (11.0, 3.0), (11.2, 3.0)]
    stops = [off.stop(i + 1, m, v, 10.0, 1.0) for i, (m, v) in enumerate(trace)]
    if stops != [False, False, False, True]:
        print(f"sigma-offset rule: {stops}")
        bad += 1
    fixed = Rule({"kind": "fixed", "max_measurements": 3, "min_measurements": 3})
    fixed.start()
    if [fixed.stop(i, 0.0, 1.0, 0.0, 1.0) for i in (1, 2, 3)] != [False, False, True]:
        print("fixed rule")
        bad += 1
    print("check: ok" if bad == 0 else f"check: {bad} problems")
    return 1 if bad else 0


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--out", required=True)
    r.add_argument("--trials", default="0:30", help="a:b, trials a..b-1")
    r.add_argument("--threads", type=int, default=1)
    r.add_argument("--max-seconds", type=float, default=0.0)
    r.add_argument("dumps", nargs="+")
    t = sub.add_parser("table")
    t.add_argument(
        "--regret",
        choices=["incumbent", "design", "absolute"],
        default="incumbent",
        help="normalisation of the final regret (see `rescale`): the loop's own incumbent "
        "after exploration (thesis), the best exploration point (common to both loops), or none",
    )
    t.add_argument("results")
    t.add_argument("dumps", nargs="+")
    h = sub.add_parser("hilbo", help="two `hilbo simulate --out` folders of the same trials, paired")
    h.add_argument("a")
    h.add_argument("b")
    c = sub.add_parser("check")
    c.add_argument("dumps", nargs="+")
    args = p.parse_args()
    if args.cmd == "run":
        cmd_run(args)
    elif args.cmd == "table":
        cmd_table(args)
    elif args.cmd == "hilbo":
        cmd_hilbo(args)
    else:
        sys.exit(cmd_check(args))


if __name__ == "__main__":
    main()
