"""A 200-evaluation ask/tell loop on Hartmann-6 through ``import hilbo``.

The same loop as ``crates/hilbo-py/examples/ask_tell.rs`` (8 Sobol
exploration points, then 192 proposals, each evaluation told with variance
1e-4), timed as a whole. Both print the wall-clock time and the best value
found; equal best values mean the two loops made the same proposals.

    cargo run --release -p hilbo-py --example ask_tell
    python bench/python/ask_tell.py            # hilbo installed from crates/hilbo-py

A wheel built for measuring should be a release build (the default of
``pip install ./crates/hilbo-py``).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import hilbo

ALPHA = [1.0, 1.2, 3.0, 3.2]
A = [
    [10.0, 3.0, 17.0, 3.5, 1.7, 8.0],
    [0.05, 10.0, 17.0, 0.1, 8.0, 14.0],
    [3.0, 3.5, 1.7, 10.0, 17.0, 8.0],
    [17.0, 8.0, 0.05, 10.0, 0.1, 14.0],
]
P = [
    [0.1312, 0.1696, 0.5569, 0.0124, 0.8283, 0.5886],
    [0.2329, 0.4135, 0.8307, 0.3736, 0.1004, 0.9991],
    [0.2348, 0.1451, 0.3522, 0.2883, 0.3047, 0.6650],
    [0.4047, 0.8828, 0.8732, 0.5743, 0.1091, 0.0381],
]


def hartmann6(x) -> float:
    """Hartmann-6, minimum -3.32237 (the arithmetic of hilbo_sim::functions, which the Rust example uses)."""
    total = 0.0
    for i in range(4):
        inner = 0.0
        for j in range(6):
            inner += A[i][j] * (float(x[j]) - P[i][j]) ** 2
        total -= ALPHA[i] * math.exp(-inner)
    return total


def run(evaluations: int) -> tuple[float, float]:
    explore = min(8, evaluations)
    start = time.perf_counter()
    space = hilbo.Space([(0.0, 1.0)] * 6)
    opt = hilbo.Optimizer(space)
    best = math.inf
    for x in space.sobol(explore, seed=0):
        y = hartmann6(x)
        best = min(best, y)
        opt.tell(x, y, 1e-4)
    for _ in range(explore, evaluations):
        x = opt.ask()
        y = hartmann6(x)
        best = min(best, y)
        opt.tell(x, y, 1e-4)
    return time.perf_counter() - start, best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("evaluations", type=int, nargs="?", default=200)
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    times = []
    for _ in range(args.repeats):
        seconds, best = run(args.evaluations)
        times.append(seconds)
        print(f"python: {args.evaluations} evaluations in {seconds:.3f} s, best {best:.6f}")
    if args.repeats > 1:
        print(f"python: median {statistics.median(times):.3f} s over {args.repeats} runs")


if __name__ == "__main__":
    main()
