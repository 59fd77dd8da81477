"""The settings of the searches, each field's bounds declared once (as scikit-learn's
``_parameter_constraints``), validated when a settings object is made.

A value out of bounds is a :class:`SettingError` that names its field, so that the command line
can say which option set it. This module imports nothing heavy (numpy only when Σ is grown), so
the command line takes its defaults from here without paying for the science's imports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, ClassVar

if TYPE_CHECKING:
    import numpy as np

#: Bounds of the search (they also bound one chunk's memory, see core/diagnosis.py).
MAX_SAMPLES = 100_000
MAX_EXPANSIONS = 10_000
MAX_RUNS = 100_000
MAX_RUNS_TIMES_ROUNDS = 2_000_000
#: The most candidates per failure (s_max) one correction may draw.
MAX_CANDIDATES = 100_000

#: The correction methods.
METHODS = ("centre", "paper")


class SettingError(ValueError):
    """A setting out of its bounds; ``field`` names it, ``str()`` says what is allowed."""

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        super().__init__(f"{field} {problem}")


@dataclass(frozen=True)
class Interval:
    """A number in ``[low, high]`` (``low_open``: ``(low, …``; ``high_open``: ``…, high)``),
    finite; ``optional``: None too."""

    low: float
    high: float
    high_open: bool = False
    whole: bool = False  # a whole number
    low_open: bool = False
    optional: bool = False

    def check(self, name: str, value) -> None:
        if value is None and self.optional:
            return
        number = float(value)
        below_high = number < self.high if self.high_open else number <= self.high
        above_low = number > self.low if self.low_open else number >= self.low
        whole = not self.whole or number.is_integer()
        if not (math.isfinite(number) and above_low and below_high and whole):
            start, end = "(" if self.low_open else "[", ")" if self.high_open else "]"
            high = "inf" if math.isinf(self.high) else _number(self.high)
            raise SettingError(name, f"must be in {start}{_number(self.low)}, {high}{end}")


def _number(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


@dataclass(frozen=True)
class OneOf:
    """One of the given strings."""

    options: tuple[str, ...]

    def check(self, name: str, value) -> None:
        if value not in self.options:
            raise SettingError(name, f"must be one of {', '.join(self.options)}")


class Validated:
    """A frozen dataclass whose fields are checked against ``constraints`` when it is made."""

    constraints: ClassVar[dict] = {}

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            if f.name in self.constraints:
                self.constraints[f.name].check(f.name, getattr(self, f.name))
        self.check_together()

    def check_together(self) -> None:
        """Constraints between fields (none by default)."""


@dataclass(frozen=True)
class SearchParams(Validated):
    """Parameters of the diagnosis search (defaults: the paper's experiment 1).

    Attributes
    ----------
    sigma : tuple[float, ...]
        ``(n_parameters,)`` initial standard deviations of the search region Σ, metres.
    samples : int
        k_max, samples per search region.
    expansion : float
        r, the ratio by which Σ grows when a region yields no diagnosis.
    max_expansions : int
        bound on the number of times Σ grows; a run that reaches it finds nothing.
    runs : int
        n, repetitions of Algorithm 1 per failure.
    alpha : float
        α, a relation is accepted when found in more than this fraction of the runs.
    """

    sigma: tuple[float, ...]
    samples: int = 200
    expansion: float = 0.05
    max_expansions: int = 200
    runs: int = 50
    alpha: float = 0.8

    constraints: ClassVar[dict] = {
        "samples": Interval(1, MAX_SAMPLES, whole=True),
        "expansion": Interval(0, 10),
        "max_expansions": Interval(0, MAX_EXPANSIONS, whole=True),
        "runs": Interval(1, MAX_RUNS, whole=True),
        "alpha": Interval(0, 1, high_open=True),
    }

    def check_together(self) -> None:
        if len(self.sigma) == 0 or not all(math.isfinite(s) and s > 0 for s in self.sigma):
            raise SettingError("sigma", "must be positive and finite")
        if self.runs * (self.max_expansions + 1) > MAX_RUNS_TIMES_ROUNDS:
            raise SettingError(
                "runs", f"× (max_expansions + 1) must be at most {MAX_RUNS_TIMES_ROUNDS:,}"
            )

    def sigma_per_round(self) -> np.ndarray:
        """``(max_expansions + 1, n_parameters)``: Σ of each search round, metres."""
        import numpy as np

        # In log space, capped: (1 + r)^i overflows for large r and i.
        log_growth = np.arange(self.max_expansions + 1) * np.log1p(self.expansion)
        growth = np.exp(np.minimum(log_growth, 600.0))
        return growth[:, None] * np.asarray(self.sigma, dtype=float)[None, :]


@dataclass(frozen=True)
class CorrectionParams(Validated):
    """Settings of the correction.

    Attributes
    ----------
    kappa : float
        κ, the gamma shape of Algorithm 2's steps (κ >= 1); ``method="paper"`` only.
    candidates : int
        s_max, candidates per failure; ``method="paper"`` only.
    method : str
        ``"centre"`` (middle of the interval where R holds) or ``"paper"`` (Algorithm 2).
    min_success : float
        A correction whose predicted success F(x*) is below this is not made, in [0, 1].
    """

    kappa: float = 2.0
    candidates: int = 10
    method: str = "centre"
    min_success: float = 0.0

    constraints: ClassVar[dict] = {
        "kappa": Interval(1, math.inf),
        "candidates": Interval(1, MAX_CANDIDATES, whole=True),
        "method": OneOf(METHODS),
        "min_success": Interval(0, 1),
    }


#: The most attempts one simulated session holds.
MAX_EPISODES = 1_000_000
#: The most diagnoses per value a sweep runs.
MAX_REPEATS = 1000


@dataclass(frozen=True)
class SweepSettings(Validated):
    """What a sweep repeats: ``repeats`` diagnoses per value (seeds S, S+1, ...)."""

    repeats: int = 5

    constraints: ClassVar[dict] = {"repeats": Interval(1, MAX_REPEATS, whole=True)}


@dataclass(frozen=True)
class TuneSettings(Validated):
    """How ``tune`` chooses Σ and α: the objective (F1 of relations), or the most recall whose
    precision is at least ``min_precision``; K-fold cross-validation; Σ per parameter or one
    ratio for all."""

    objective: str = "f1"
    min_precision: float | None = None
    folds: int = 5
    per_parameter: bool = False

    constraints: ClassVar[dict] = {
        "objective": OneOf(("f1",)),
        "min_precision": Interval(0, 1, low_open=True, optional=True),
        "folds": Interval(2, 100, whole=True),
    }


#: F's kernels (core.success_model): a length scale per parameter and a noise term; the paper's.
KERNELS = ("ard", "paper")


@dataclass(frozen=True)
class LearnSettings(Validated):
    """How ``learn`` fits F: its kernel, one of :data:`KERNELS`."""

    kernel: str = "ard"

    constraints: ClassVar[dict] = {"kernel": OneOf(KERNELS)}


@dataclass(frozen=True)
class SimulationSettings(Validated):
    """A simulated session: its number of attempts."""

    episodes: int = 100

    constraints: ClassVar[dict] = {"episodes": Interval(1, MAX_EPISODES, whole=True)}


@dataclass(frozen=True)
class GateThresholds(Validated):
    """How much worse a new model may be before it is not promoted.

    Attributes
    ----------
    auc_drop : float
        largest allowed fall of the held-out AUC, in [0, 1].
    calibration_rise : float
        largest allowed rise of the expected calibration error (10 bins), in [0, 1].
    max_rejected : float
        largest share of the recorded successes the new model may newly reject (the current
        model accepted them), in [0, 1].
    closed_loop_drop : float
        largest allowed fall of the simulated closed-loop success rate, in [0, 1].
    """

    auc_drop: float = 0.02
    calibration_rise: float = 0.02
    max_rejected: float = 0.05
    closed_loop_drop: float = 0.05

    constraints: ClassVar[dict] = {
        "auc_drop": Interval(0, 1),
        "calibration_rise": Interval(0, 1),
        "max_rejected": Interval(0, 1),
        "closed_loop_drop": Interval(0, 1),
    }
