"""hilbo.VirtualSubject, and the README's lab loop run as written."""

from __future__ import annotations

import contextlib
import io
import re

import numpy as np
import pytest

import hilbo
from conftest import REPO


def test_the_same_seed_gives_the_same_person_and_breaths():
    a, b = hilbo.VirtualSubject(seed=3), hilbo.VirtualSubject(seed=3)
    x = a.space.sobol(1)[0]
    a.set(x)
    b.set(x)
    assert [a.breath() for _ in range(20)] == [b.breath() for _ in range(20)]
    assert a.optimum == b.optimum
    assert hilbo.VirtualSubject(seed=4).optimum != a.optimum


def test_breath_times_restart_at_each_setting_and_follow_the_response():
    p = hilbo.VirtualSubject(seed=1, noise_cv=0.0)
    est = hilbo.MetabolicEstimator("ukf")
    p.set(p.optimum)
    t_prev, powers = 0.0, []
    for _ in range(80):
        t, vo2, vco2 = p.breath()
        assert 2.0 <= t - t_prev <= 3.0
        t_prev = t
        powers.append(est.power(vo2, vco2))
    # From zero assistance down to the optimum, first order: the cost falls.
    assert powers[0] > powers[-1]
    assert abs(powers[-1] - p.cost(p.optimum)) / p.cost(p.optimum) < 0.05
    session = p.time_s
    p.set(None)
    t, _, _ = p.breath()
    assert 0.0 < t <= 3.0 and p.time_s > session


def test_the_truth_and_bad_input():
    p = hilbo.VirtualSubject(seed=2)
    assert p.share(p.optimum) == pytest.approx(1.0, abs=1e-9)
    x = p.space.sobol(1)[0]
    assert p.share(x) < 1.0
    assert p.cost(x) > p.cost(p.optimum)
    lo, hi = p.space.bounds[0]
    with pytest.raises(ValueError):
        p.set(np.array([hi + 1.0, *p.optimum[1:]]))
    with pytest.raises(ValueError, match="tau_s"):
        hilbo.VirtualSubject(tau_s=0.0)
    with pytest.raises(ValueError, match="noise_cv"):
        hilbo.VirtualSubject(noise_cv=2.0)


def test_the_readme_example_runs_as_written():
    readme = (REPO / "README.md").read_text()
    section = readme.split("## From Python", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert len(code.strip().splitlines()) <= 13
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md", "exec"), {})
    share = re.search(r"(\d+)% of the achievable reduction", out.getvalue())
    assert share and 50 <= int(share.group(1)) <= 100, out.getvalue()
