"""BoTorch as the proposer of `hilbo study --variant earlier-studies-external`.

The earlier studies' protocol (fixed 2-minute windows, the fixed-tau
least-squares estimate) with BoTorch choosing the settings, on the very
sessions hilbo runs, so it is paired with every other configuration of the
study by member:

    hilbo study --subjects held-out --budgets 8,16,40 --variant earlier-studies \
      --variant earlier-studies-external --proposer "python bench/peers/study_botorch.py"

hilbo starts this program once per session and writes one JSON request per
line (`crates/hilbo/src/cmd/study/external.rs`):
{"request": "next" | "best", "seed", "bounds": [[lo, hi], ...], "x", "y", "yvar"};
it answers each with {"x": [...]}. The model and proposal are the reference
loop's (`paired.ReferenceModel`), refitted at every request: "next" is the
maximiser of log-EI below the lowest posterior mean at the measured
settings, "best" the measured setting of lowest posterior mean (the
incumbent).
"""

from __future__ import annotations

import json
import pathlib
import sys
import warnings

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))


def main():
    warnings.filterwarnings("ignore")
    import torch

    from paired import ReferenceModel

    torch.set_num_threads(1)
    reference = None
    for line in sys.stdin:
        req = json.loads(line)
        torch.manual_seed((req["seed"] + len(req["x"])) % (2**31))
        if reference is None:
            reference = ReferenceModel(req["bounds"])
        inc, mu_inc, _ = reference.fit(req["x"], req["y"], req["yvar"])
        x = req["x"][inc] if req["request"] == "best" else reference.propose(mu_inc)
        print(json.dumps({"x": x}), flush=True)


if __name__ == "__main__":
    main()
