"""Shared fixtures: the ``hilbo`` binary for the journal tests."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="session")
def hilbo_bin() -> str:
    """The ``hilbo`` command line: ``$HILBO_BIN``, else a build in ``target/``, else ``PATH``."""
    candidates = [os.environ.get("HILBO_BIN")]
    candidates += [str(REPO / "target" / p / "hilbo") for p in ("debug", "release")]
    candidates.append(shutil.which("hilbo"))
    for c in candidates:
        if c and os.access(c, os.X_OK):
            return c
    pytest.fail(
        "no hilbo binary: set HILBO_BIN, or build one with `cargo build -p hilbo` "
        "(scripts/test.sh does)"
    )
