"""Paired ablation tables from `hilbo simulate` runs (no Python peers needed).

Every `hilbo simulate --out DIR` run writes DIR/trials.csv (trial,
final_regret, evaluations, ...). Runs of one function, rule and P_w with the
same --seed see the same trials (exploration design and noise draws), so two
variants are compared trial by trial.

    python3 ablate.py ROOT BASELINE VARIANT [VARIANT ...]

reads ROOT/<variant>/<cell>/trials.csv for every cell folder under
ROOT/<BASELINE> and prints one Markdown row per cell and variant (the
baseline row on the trials all listed variants have): mean /
median final regret, share of trials above 1, mean evaluations, and the
paired difference variant - baseline with a 95 % t-interval (and the
number of trials it is better in).
"""

from __future__ import annotations

import csv
import math
import pathlib
import statistics
import sys

T975 = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
    2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
    2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
]


def read(path):
    rows = {}
    with open(path) as fh:
        for r in csv.DictReader(fh):
            rows[int(r["trial"])] = (float(r["final_regret"]), int(r["evaluations"]))
    return rows


def describe(values, evals):
    above = sum(1 for v in values if v > 1.0) / len(values)
    return (
        f"{statistics.fmean(values):.3f} / {statistics.median(values):.3f} ({above:.0%}), "
        f"{statistics.fmean(evals):.0f} ev."
    )


def main():
    if len(sys.argv) < 4:
        print(__doc__)
        sys.exit(2)
    root = pathlib.Path(sys.argv[1])
    base = sys.argv[2]
    variants = sys.argv[3:]
    print("| cell | variant | trials | mean / median (> 1), evaluations | variant - baseline [95 % t] | better in |")
    print("|---|---|---|---|---|---|")
    for cell in sorted(p.name for p in (root / base).iterdir() if (p / "trials.csv").exists()):
        b = read(root / base / cell / "trials.csv")
        # The baseline row describes the trials every listed variant has.
        shared = set(b)
        for var in variants:
            path = root / var / cell / "trials.csv"
            if path.exists():
                shared &= set(read(path))
        bs = [b[t] for t in sorted(shared)] or list(b.values())
        print(f"| {cell} | {base} | {len(bs)} | {describe([v for v, _ in bs], [e for _, e in bs])} | | |")
        for var in variants:
            path = root / var / cell / "trials.csv"
            if not path.exists():
                continue
            v = read(path)
            common = sorted(set(b) & set(v))
            if not common:
                continue
            diffs = [v[t][0] - b[t][0] for t in common]
            n = len(diffs)
            mean = statistics.fmean(diffs)
            half = (T975[n - 2] if n - 1 <= 30 else 1.96) * statistics.stdev(diffs) / math.sqrt(n) if n > 1 else math.nan
            better = sum(1 for d in diffs if d < 0)
            print(
                f"| | {var} | {n} | {describe([v[t][0] for t in common], [v[t][1] for t in common])} "
                f"| {mean:+.3f} ± {half:.3f} | {better}/{n} |"
            )


if __name__ == "__main__":
    main()
