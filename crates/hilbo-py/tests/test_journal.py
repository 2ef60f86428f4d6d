"""A journal written by ``hilbo run`` read back, row for row as ``hilbo export``."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

import hilbo

# A short session on the virtual subject (as crates/hilbo/tests/cli/run.rs).
SMALL = """
seed = 4
exploration = 3
max_breaths = 12
min_breaths = 3
max_seconds = 60.0
break_min = 0.5
[estimator]
tune = false
"""


@pytest.fixture(scope="module")
def session(hilbo_bin, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("session")
    (d / "exp.toml").write_text(SMALL)
    args = [hilbo_bin, "run", "--config", "exp.toml", "--speed", "max", "--budget-min", "3"]
    args += ["--no-dashboard", "--json", "--journal", "j.sqlite"]
    subprocess.run(args, cwd=d, check=True, capture_output=True, timeout=600)
    return d / "j.sqlite"


def test_read_journal_matches_hilbo_export(hilbo_bin, session):
    j = hilbo.read_journal(session)
    exported = json.loads(
        subprocess.run(
            [hilbo_bin, "export", str(session), "--json"], check=True, capture_output=True
        ).stdout
    )
    assert j.finished
    assert j.evaluations == exported["evaluations"]
    assert j.proposals == exported["proposals"]
    assert j.breaths == exported["breaths"]
    assert j.decisions == exported["decisions"]
    assert j.summary == exported["summary"]
    assert len(j.parameters) == 6 and j.unit in ("W", "W/kg")
    phases = {e["phase"] for e in j.evaluations}
    assert "exploration" in phases and len(j.evaluations) >= 4
    told = [e for e in j.evaluations if e["told"]]
    assert all(e["mean"] is not None and e["variance"] >= 0 for e in told)
    assert all(b["accepted"] or b["reason"] for b in j.breaths)
    assert "Journal(" in repr(j)


def test_dataframes(session):
    pandas = pytest.importorskip("pandas")
    j = hilbo.read_journal(session)
    frames = j.to_pandas()
    ev = frames["evaluations"]
    assert isinstance(ev, pandas.DataFrame)
    assert len(ev) == len(j.evaluations)
    for name in j.parameters:
        assert name in ev.columns
    assert list(ev["mean"]) == [e["mean"] for e in j.evaluations]
    assert len(frames["breaths"]) == len(j.breaths)
    with pytest.raises(ValueError, match="unknown table"):
        j.dataframe("nothing")


def test_missing_and_foreign_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="no journal at"):
        hilbo.read_journal(tmp_path / "none.sqlite")
    junk = tmp_path / "junk.sqlite"
    junk.write_text("not a database")
    with pytest.raises(OSError, match="not a hilbo journal"):
        hilbo.read_journal(junk)
