"""Type stubs of the compiled part of hilbo (the Rust crate ``hilbo-py``)."""

from __future__ import annotations

from os import PathLike
from typing import Any, Dict, Iterator, List, Mapping, Optional, Sequence, Tuple, Union, final

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike
FloatArray = npt.NDArray[np.float64]
EstimateLike = Union["Estimate", Tuple[float, float]]

@final
class Estimate:
    """A Gaussian belief ``N(mean, variance)`` about a cost.

    Unpacks as a pair: ``mean, variance = estimate``. ``ValueError`` for a
    non-finite mean or a negative or non-finite variance.
    """

    def __init__(self, mean: float, variance: float) -> None: ...
    @property
    def mean(self) -> float: ...
    @property
    def variance(self) -> float: ...
    @property
    def std(self) -> float:
        """The standard deviation."""
    def __iter__(self) -> Iterator[float]: ...

@final
class Space:
    """A box of named parameters.

    ``Space({"peak_force": (100, 300), "onset": (0, 40)})``, or a sequence
    of ``(lower, upper)`` pairs (parameters named ``x1, x2, ...``);
    ``units`` maps names to units. ``ValueError`` for empty or reversed
    bounds, non-finite bounds or duplicate names.
    """

    def __init__(
        self,
        bounds: Union[Mapping[str, Tuple[float, float]], Sequence[Tuple[float, float]]],
        *,
        units: Optional[Mapping[str, str]] = None,
    ) -> None: ...
    @staticmethod
    def from_toml(text: str) -> Space:
        """A space from the TOML of ``hilbo suggest --space``."""
    @property
    def dim(self) -> int: ...
    @property
    def names(self) -> List[str]: ...
    @property
    def units(self) -> List[Optional[str]]: ...
    @property
    def bounds(self) -> FloatArray:
        """The ``(dim, 2)`` array of (lower, upper) rows."""
    def sobol(self, n: int, *, seed: int = 0) -> FloatArray:
        """``n`` scrambled Sobol points in the space, an ``(n, dim)`` array."""
    def contains(self, x: ArrayLike) -> bool:
        """Whether ``x`` is inside the bounds (``ValueError`` for a wrong length)."""
    def __len__(self) -> int: ...

@final
class Incumbent:
    """The observed setting with the lowest posterior mean, and its posterior."""

    @property
    def index(self) -> int: ...
    @property
    def x(self) -> FloatArray: ...
    @property
    def estimate(self) -> Estimate: ...
    @property
    def mean(self) -> float: ...
    @property
    def variance(self) -> float: ...

@final
class Optimizer:
    """The ask/tell Bayesian optimiser of hilbo.

    A Gaussian process with the told variance of every evaluation on its
    diagonal (thesis eq 1.11), MAP hyperparameters refitted after new data,
    log-EI maximised over the space; with ``mcmc`` the proposal averages
    log-EI over slice-sampled hyperparameters (thesis 1.3). ``mcmc`` is
    ``True`` or a dict of chain settings (``samples``, ``burn_in``,
    ``thinning``, ``step_width``, ``max_step_out``, ``seed``).
    ``options`` are further fields of the Rust ``OptimizerParams``
    (``noise_scale``, ``learn_noise``, ``refit_every``, ``candidates``,
    ``restarts``, ``incumbent``, ...). ``kernel`` is ``"matern52"``,
    ``"matern32"``, ``"matern12"`` or ``"se"``.
    """

    def __init__(
        self,
        space: Space,
        *,
        seed: int = 0,
        kernel: str = "matern52",
        mcmc: Union[None, bool, Mapping[str, Any]] = None,
        **options: Any,
    ) -> None: ...
    @property
    def space(self) -> Space: ...
    @property
    def mcmc(self) -> bool: ...
    @property
    def observations(self) -> Tuple[FloatArray, FloatArray, FloatArray]:
        """``(X, means, variances)`` of the evaluations told so far."""
    @property
    def hyperparameters(self) -> Optional[Dict[str, Any]]: ...
    @property
    def options(self) -> Dict[str, Any]: ...
    @property
    def last_proposal(self) -> Optional[Dict[str, Any]]:
        """The last ``ask``'s proposal: ``x``, ``acquisition`` (log-EI),
        ``mean``, ``variance``, ``incumbent_mean``, ``observations``,
        ``method`` and ``samples``."""
    def tell(self, x: ArrayLike, mean: float, variance: float) -> None:
        """Add a finished evaluation: setting, estimated cost, its variance."""
    def ask(self) -> FloatArray:
        """The next setting to measure (``RuntimeError`` before any ``tell``)."""
    def posterior(self, X: ArrayLike) -> Tuple[FloatArray, FloatArray]:
        """Posterior means and variances of the latent cost at the rows of ``X``."""
    def best(self) -> Incumbent:
        """The incumbent: the observed setting with the lowest posterior mean."""
    def to_json(self) -> str:
        """The saved state (the Rust ``OptimizerState`` as JSON)."""
    @staticmethod
    def from_json(
        text: str, *, mcmc: Union[None, bool, Mapping[str, Any]] = None
    ) -> Optimizer:
        """Restore a saved optimiser; it proposes the same next point."""
    def __len__(self) -> int: ...

@final
class BreathUpdate:
    """The outcome of one breath fed to a :class:`MetabolicEstimator`."""

    @property
    def accepted(self) -> bool: ...
    @property
    def reason(self) -> Optional[str]:
        """Why the breath was rejected: ``"non_finite"``, ``"vo2_out_of_range"``,
        ``"vco2_out_of_range"``, ``"rer_out_of_range"``, ``"duplicate_time"``
        or ``"time_backwards"``; ``None`` when accepted."""
    @property
    def power(self) -> Optional[float]: ...
    @property
    def estimate(self) -> Optional[Estimate]: ...
    @property
    def mean(self) -> Optional[float]: ...
    @property
    def variance(self) -> Optional[float]: ...
    @property
    def gap_s(self) -> Optional[float]: ...

@final
class MetabolicEstimator:
    """Breath filter, energy equation and estimator of the steady-state cost.

    ``kind`` is ``"ukf"`` (the metabolic UKF, eq 2.1/2.5), ``"kf"`` (the
    scalar Kalman filter; needs ``prior_mean``, ``prior_variance``,
    ``measurement_variance``, ``process_variance``), ``"least-squares"``
    (fixed ``tau_s``) or ``"window"`` (``window_s``). ``config`` are the
    fields of the Rust config of that estimator; ``breath_filter`` the
    fields of ``BreathFilterConfig``. ``energy`` is ``"brockway"``,
    ``"peronnet-massicotte"`` or ``"weir"``.
    """

    def __init__(
        self,
        kind: str = "ukf",
        *,
        energy: str = "brockway",
        body_mass_kg: Optional[float] = None,
        breath_filter: Optional[Mapping[str, Any]] = None,
        **config: Any,
    ) -> None: ...
    @property
    def kind(self) -> str: ...
    @property
    def unit(self) -> str: ...
    @property
    def estimate(self) -> Optional[Estimate]: ...
    @property
    def accepted(self) -> int: ...
    @property
    def rejections(self) -> Dict[str, int]: ...
    def power(self, vo2_ml_min: float, vco2_ml_min: float) -> float: ...
    def update(self, time_s: float, vo2_ml_min: float, vco2_ml_min: float) -> BreathUpdate:
        """Feed one breath (time since the start of the evaluation, mL/min)."""
    def reset(self, previous: Optional[EstimateLike] = None) -> None:
        """Start a new evaluation, from the previous setting's estimate if given."""

@final
class Decision:
    """A stopping rule's decision after one measurement."""

    @property
    def step(self) -> int: ...
    @property
    def stop(self) -> bool: ...
    @property
    def verdict(self) -> str: ...
    @property
    def reason(self) -> Optional[str]: ...
    @property
    def kind(self) -> str: ...
    @property
    def statistic(self) -> float: ...
    @property
    def threshold(self) -> float: ...
    @property
    def crossed(self) -> bool: ...
    @property
    def probability_of_improvement(self) -> Optional[float]: ...
    def __bool__(self) -> bool: ...

class StoppingRule:
    """A stopping rule, consulted after every measurement of an evaluation."""

    @property
    def step(self) -> int: ...
    @property
    def max_measurements(self) -> int: ...
    @property
    def kind(self) -> str: ...
    @property
    def config(self) -> Dict[str, Any]: ...
    def start_evaluation(self) -> None: ...
    def decide(self, estimate: EstimateLike, incumbent: EstimateLike) -> Decision:
        """Decide after the next measurement (continue or stop, with the statistic)."""
    def adapt(self, means: ArrayLike, variances: ArrayLike, *, window: int = 5) -> StoppingRule:
        """The same rule with per-step thresholds from exploration traces (Algorithm 2)."""

@final
class FixedWindow(StoppingRule):
    def __init__(self, max_measurements: int) -> None: ...

@final
class SigmaOffset(StoppingRule):
    def __init__(
        self,
        max_measurements: int,
        offset: Union[float, Sequence[float]],
        *,
        min_measurements: int = 1,
    ) -> None: ...

@final
class Gittins(StoppingRule):
    def __init__(
        self,
        max_measurements: int,
        *,
        success_threshold: float = 0.5,
        index_threshold: Union[None, float, Sequence[float]] = None,
        min_successes: Optional[int] = None,
        min_measurements: int = 1,
        alpha0: float = 1.0,
        beta0: float = 1.0,
        tolerance: Optional[float] = None,
    ) -> None: ...

def gittins_index(
    alpha: float, beta: float, discount: float, *, tolerance: Optional[float] = None
) -> float:
    """The Gittins index of the Beta state ``(alpha, beta)`` at ``discount``."""

@final
class VirtualSubject:
    """The virtual person of ``hilbo run``: six-parameter device space,
    first-order response, noisy breaths on a simulated clock."""

    def __init__(self, seed: int = 0, *, tau_s: float = 42.0, noise_cv: float = 0.15) -> None: ...
    @property
    def space(self) -> Space: ...
    @property
    def time_s(self) -> float: ...
    @property
    def optimum(self) -> List[float]: ...
    def set(self, x: Optional[ArrayLike]) -> None:
        """Send the device ``x`` (or zero assistance with ``None``) from now on."""
    def breath(self) -> Tuple[float, float, float]:
        """``(seconds since the last set, VO2, VCO2)`` of the next breath."""
    def cost(self, x: ArrayLike) -> float:
        """The true steady-state cost of ``x`` (W)."""
    def share(self, x: ArrayLike) -> float:
        """The share of the achievable reduction ``x`` reaches (1 at the optimum)."""

def _read_journal_json(path: Union[str, PathLike[str]]) -> Tuple[str, List[str]]: ...
