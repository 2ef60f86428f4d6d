"""hilbo: human-in-the-loop Bayesian optimisation with an estimator stopping process.

A thin Python layer over the Rust crates of hilbo; every number is computed
by the same code as the ``hilbo`` command line and a live session:

- :class:`Space` and :class:`Optimizer`: the ask/tell Bayesian optimiser
  (Gaussian process with a fixed noise variance per evaluation, log-EI,
  MAP or fully Bayesian hyperparameters);
- :class:`MetabolicEstimator`: breath filter, energy equation (Brockway by
  default) and an estimator of the steady-state cost (UKF, scalar Kalman
  filter, fixed-tau least squares, window mean), one breath at a time;
- :class:`FixedWindow`, :class:`SigmaOffset`, :class:`Gittins`: the
  stopping rules, with adaptive thresholds (:meth:`StoppingRule.adapt`),
  and :func:`gittins_index`;
- :func:`read_journal`: a session journal (``hilbo run``) as lists of dicts,
  or pandas DataFrames;
- :class:`VirtualSubject`: the virtual person of ``hilbo run``, a cart to
  try a loop on.

Bad input raises ``ValueError`` (or ``TypeError``) naming the argument,
with the message the command line prints; numerical failures raise
``RuntimeError``. The GIL is released while fits, MCMC chains, Gittins
tables and journal reads run.
"""

from __future__ import annotations

import json
import warnings
from typing import Any, Dict, List, Optional

from ._hilbo import (
    BreathUpdate,
    Decision,
    Estimate,
    FixedWindow,
    Gittins,
    Incumbent,
    MetabolicEstimator,
    Optimizer,
    SigmaOffset,
    Space,
    StoppingRule,
    VirtualSubject,
    __version__,
    _read_journal_json,
    gittins_index,
)

__all__ = [
    "BreathUpdate",
    "Decision",
    "Estimate",
    "FixedWindow",
    "Gittins",
    "Incumbent",
    "Journal",
    "MetabolicEstimator",
    "Optimizer",
    "SigmaOffset",
    "Space",
    "StoppingRule",
    "VirtualSubject",
    "__version__",
    "gittins_index",
    "read_journal",
]

#: The tables of a journal, each a list of dicts.
TABLES = (
    "evaluations",
    "proposals",
    "breaths",
    "decisions",
    "malformed",
    "device_commands",
    "alarms",
)


class Journal:
    """A session journal as read by ``hilbo export`` (see :func:`read_journal`).

    Attributes:
        path: the journal file.
        finished: whether the session finished (a summary was journaled).
        parameters: the parameter names, the order of every ``setting``.
        unit: the unit of the costs (``"W"`` or ``"W/kg"``).
        evaluations, proposals, breaths, decisions, malformed,
        device_commands, alarms: the rows, each a list of dicts with the
            keys of ``hilbo export --json``.
        summary: the final summary (``None`` for an unfinished session).
        partial_summary: for an unfinished session, the summary so far.
        in_progress: for an unfinished session, the evaluation being measured.
        config: the journaled experiment config.
        header: the journal's header (program, source, device, seed, counts).
    """

    def __init__(self, document: Dict[str, Any]) -> None:
        header = document["journal"]
        self.path: str = header["path"]
        self.header: Dict[str, Any] = header
        self.parameters: List[str] = list(header["parameters"])
        self.unit: str = header["unit"]
        self.finished: bool = document["finished"]
        self.evaluations: List[Dict[str, Any]] = document["evaluations"]
        self.proposals: List[Dict[str, Any]] = document["proposals"]
        self.breaths: List[Dict[str, Any]] = document["breaths"]
        self.decisions: List[Dict[str, Any]] = document["decisions"]
        self.malformed: List[Dict[str, Any]] = document["malformed"]
        self.device_commands: List[Dict[str, Any]] = document["device_commands"]
        self.alarms: List[Dict[str, Any]] = document["alarms"]
        self.summary: Optional[Dict[str, Any]] = document["summary"]
        self.partial_summary: Optional[Dict[str, Any]] = document["partial_summary"]
        self.in_progress: Optional[Dict[str, Any]] = document["in_progress"]
        self.config: Dict[str, Any] = document["config"]

    def dataframe(self, table: str) -> Any:
        """One table as a pandas DataFrame, a setting as one column per parameter.

        ``table`` is one of :data:`TABLES`. Raises ``ImportError`` when
        pandas is not installed and ``ValueError`` for an unknown table.
        """
        if table not in TABLES:
            raise ValueError(
                f"table: unknown table `{table}`; expected one of: {', '.join(TABLES)}"
            )
        try:
            import pandas
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError(
                "Journal.dataframe needs pandas (pip install pandas); "
                "the rows are in Journal." + table + " as lists of dicts"
            ) from e
        rows = [_flatten(row, self.parameters) for row in getattr(self, table)]
        return pandas.DataFrame(rows)

    def to_pandas(self) -> Dict[str, Any]:
        """Every table as a pandas DataFrame, by name (see :meth:`dataframe`)."""
        return {name: self.dataframe(name) for name in TABLES}

    def __repr__(self) -> str:
        return (
            f"Journal({self.path!r}, finished={self.finished}, "
            f"evaluations={len(self.evaluations)}, proposals={len(self.proposals)}, "
            f"breaths={len(self.breaths)})"
        )


def _flatten(row: Dict[str, Any], names: List[str]) -> Dict[str, Any]:
    """A row with its ``setting`` spread into one column per parameter."""
    out = dict(row)
    setting = out.pop("setting", None)
    if isinstance(setting, list) and len(setting) == len(names):
        for name, value in zip(names, setting):
            out[name] = value
    elif setting is not None:
        out["setting"] = setting
    return out


def read_journal(path: Any) -> Journal:
    """Read a session journal (``hilbo-session.sqlite``) written by ``hilbo run``.

    The rows are those of ``hilbo export --json``, read by the same Rust
    code: the finished evaluations, the proposals, every breath (accepted or
    rejected, with the reason), every stopping decision, the alarms and the
    summary. An unfinished session (killed, or still running) is read too:
    ``finished`` is then false and ``partial_summary`` holds the summary so
    far. Lost or damaged events are reported as warnings, as ``hilbo export``
    prints them.

    Raises ``FileNotFoundError`` when there is no file at ``path``, and
    ``OSError`` when it is not a readable hilbo journal.
    """
    text, notes = _read_journal_json(str(path))
    for note in notes:
        warnings.warn(note, stacklevel=2)
    return Journal(json.loads(text))
