"""The paper's Test 1 and Test 2 (section 3), as functions that return plain results.

* **Test 1** compares Newton with gradient descent at the same step size
  :math:`\\alpha`, both in the normalised form of eqs. 7-9: the minimum reach
  distance :math:`\\rho_{(15,j)} - \\rho_0` of the last link (Table 2) and the
  oscillation of the first joint (figs. 5-6), counted while the arm still
  approaches the goal (:func:`find_settle_iteration`) and over the whole run.
* **Test 2** compares the iterations Newton, gradient descent and momentum need
  to bring the end effector within 0.02 m of the goal (Table 4), each at the
  largest :math:`\\alpha` that never enters a :math:`\\rho_0` zone.

Every planner run is certified step by step against the obstacle zones
(:mod:`controllers.sweep`), and its summary is cached on disk so that an
interrupted reproduction resumes where it stopped.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from controllers.controller import Controller
from controllers.field import PotentialField
from controllers.gradient import GradientController
from controllers.momentum import MomentumController
from controllers.newton import DampingParams, NewtonController
from controllers.paper import PAPER_SETUP, TEST1, TEST2, PaperScene, PaperSetup
from controllers.planner import GOAL_TOLERANCE, PlanResult, plan

METHODS = ("newton", "gradient", "momentum")
TEST1_METHODS = ("newton", "gradient")

#: Window of the settle rule of :func:`find_settle_iteration` [iterations].
SETTLE_WINDOW = 100
#: Least approach to the goal over :data:`SETTLE_WINDOW` that still counts as progress [m]
#: (5 % of the 0.02 m goal tolerance of Test 2).
SETTLE_PROGRESS = 1e-3


@dataclass(frozen=True)
class ReproductionConfig:
    """Everything a reproduction run depends on.

    Attributes:
        setup: Arm, obstacles and potential parameters.
        damping: Newton damping.
        momentum: :math:`\\beta` of the heavy ball.
        test1_iterations: Length of the Test 1 runs ("after a period of time",
            the paper says); a run also stops when it reaches the goal.
        newton_budget: Iteration budget of a Newton run in Test 2.
        first_order_budget: Iteration budget of a gradient or momentum run in
            Test 2 (the paper's gradient descent needed 18,073).
        alpha_max: Largest step size tried.
        alpha_min: Smallest step size tried.
        grid_ratio: Ratio between neighbouring step sizes of the coarse search.
        refine_steps: Bisections (in log scale) between the largest admissible
            step size and the next larger one.
    """

    setup: PaperSetup = PAPER_SETUP
    damping: DampingParams = field(default_factory=DampingParams)
    momentum: float = 0.9
    test1_iterations: int = 3000
    newton_budget: int = 2000
    first_order_budget: int = 200_000
    alpha_max: float = 1.0
    alpha_min: float = 1e-7
    grid_ratio: float = 2.0
    refine_steps: int = 4

    def fingerprint(self) -> str:
        """A short hash of the configuration, to key cached runs."""
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True, default=str).encode()).hexdigest()[:16]

    def alpha_grid(self) -> list[float]:
        """Step sizes of the coarse search, largest first."""
        grid, alpha = [], self.alpha_max
        while alpha >= self.alpha_min:
            grid.append(alpha)
            alpha /= self.grid_ratio
        return grid

    def budget(self, method: str) -> int:
        """Test 2 iteration budget of ``method``."""
        return self.newton_budget if method == "newton" else self.first_order_budget


#: Why each value of :class:`ReproductionConfig` is what it is; the report prints this table.
CONFIG_REASONS: dict[str, str] = {
    "damping": (
        "Not given. Damped least squares moves the joints by at most |e| / (2 sqrt(lambda)) per full step; "
        "1 m^2 keeps the full Newton step from the farthest start (2 m from the goal) within 1 rad."
    ),
    "momentum": "Not given; 0.9 is the customary heavy-ball coefficient (Qian 1999, the paper's ref. 28).",
    "test1_iterations": (
        "The paper runs Test 1 'for a period of time'; 3000 iterations are several times what Newton needs to settle."
    ),
    "newton_budget": "Test 2 budget of a Newton run: 36x the paper's 55 iterations.",
    "first_order_budget": "Test 2 budget of a gradient or momentum run: 11x the paper's 18,073 iterations.",
    "alpha search": (
        "alpha is halved from 1 until a run reaches the goal (Test 2) or completes (Test 1) without entering a rho0 "
        "zone, then bisected 4 times (log scale) towards the next larger value."
    ),
}


class RunSummary(NamedTuple):
    """What the step-size search keeps of one planner run."""

    alpha: float
    iterations: int
    reached: bool
    collided: bool
    min_clearance: float


class AlphaSearch(NamedTuple):
    """Outcome of a step-size search.

    Attributes:
        alpha: The chosen step size.
        admissible: Whether ``alpha`` met the criterion (else it is the
            smallest step size tried).
        trials: Every run of the search, in the order tried.
    """

    alpha: float
    admissible: bool
    trials: tuple[RunSummary, ...]


class Test1Method(NamedTuple):
    """Test 1 figures of one method (Table 2, figs. 3-8).

    Attributes:
        alpha: The shared step size [rad].
        min_reach_distance: Smallest :math:`\\rho_{(15,j)} - \\rho_0` along the run [m].
        first_joint_sign_changes: Sign changes of the first joint's step over the whole run.
        approach_sign_changes: The same over the approach phase, the steps
            before ``settle_iteration`` (all of them when the run never settles).
        settle_iteration: Where the run settles by :func:`find_settle_iteration`
            (``None``: it still approaches the goal at the end).
        iterations: Updates applied.
        reached: The end effector got within the goal tolerance.
        collided: The run entered a :math:`\\rho_0` zone.
        result: The planner run.
        last_link_distances: ``(k + 1, m)`` :math:`\\rho_{(15,j)}` along the run [m].
    """

    alpha: float
    min_reach_distance: float
    first_joint_sign_changes: int
    approach_sign_changes: int
    settle_iteration: int | None
    iterations: int
    reached: bool
    collided: bool
    result: PlanResult
    last_link_distances: NDArray[np.float64]


class Test2Method(NamedTuple):
    """Test 2 figures of one method (Table 4, fig. 9)."""

    alpha: float
    iterations: int | None
    reached: bool
    collided: bool
    search: AlphaSearch
    result: PlanResult


def make_controller(
    method: str, field_: PotentialField, alpha: float, normalized: bool, config: ReproductionConfig
) -> Controller:
    """The controller called ``method`` on ``field_`` with step size ``alpha``."""
    if method == "newton":
        return NewtonController(field_, alpha, normalized=normalized, damping=config.damping)
    if method == "gradient":
        return GradientController(field_, alpha, normalized=normalized)
    if method == "momentum":
        return MomentumController(field_, alpha, momentum=config.momentum, normalized=normalized)
    raise ValueError(f"method must be one of {METHODS}, got {method!r}")


class RunCache:
    """Summaries of finished runs in ``directory`` (``None``: keep nothing)."""

    def __init__(self, directory: Path | None, config: ReproductionConfig) -> None:
        self.directory = directory
        self.fingerprint = config.fingerprint()
        if directory is not None:
            directory.mkdir(parents=True, exist_ok=True)

    def _path(self, key: str) -> Path | None:
        if self.directory is None:
            return None
        return self.directory / (hashlib.sha256(f"{self.fingerprint}:{key}".encode()).hexdigest()[:24] + ".json")

    def get(self, key: str) -> RunSummary | None:
        path = self._path(key)
        if path is None or not path.exists():
            return None
        return RunSummary(**json.loads(path.read_text()))

    def put(self, key: str, summary: RunSummary) -> None:
        path = self._path(key)
        if path is not None:
            temporary = path.with_suffix(".tmp")
            temporary.write_text(json.dumps(summary._asdict()))
            temporary.replace(path)  # atomic: an interruption never leaves half a file


class Progress(Protocol):
    """Told about every planner run of a reproduction."""

    def __call__(self, message: str, *, done: bool = False) -> None:
        """``message`` says what runs now; ``done`` is set once per finished experiment.

        An experiment is one method's final run at its chosen step size (a
        Test 1 method, or a Test 2 method in one form and parameter set); the
        step-size searches before it report with ``done=False``.
        """


def run_plan(
    method: str, scene: PaperScene, alpha: float, normalized: bool, budget: int, config: ReproductionConfig
) -> PlanResult:
    """One certified planner run from the paper's upright start."""
    field_ = config.setup.make_field(scene)
    controller = make_controller(method, field_, alpha, normalized, config)
    return plan(controller, config.setup.start_configuration(), tolerance=GOAL_TOLERANCE, max_iterations=budget)


def warm_up_kernels(config: ReproductionConfig) -> None:
    """Run every method in both forms and scenes for three iterations, and the last-link distances once.

    This makes numba compile every kernel the reproduction uses (about a minute,
    the first time on a machine) or load it from its on-disk cache (later runs),
    so that a caller can say so instead of sitting silent in the first real run.
    """
    for method in METHODS:
        for normalized in (False, True):
            for scene, alpha in itertools.product((TEST1, TEST2), (config.alpha_min, config.alpha_max)):
                # Short steps run on (the momentum kernel then sees its own velocity); long ones reach the sweep
                # certification and the collision paths.
                run_plan(method, scene, alpha, normalized, 3, config)
    compute_last_link_distances(config.setup.make_field(TEST1), config.setup.start_configuration()[None, :])


def _summarise(result: PlanResult, alpha: float) -> RunSummary:
    return RunSummary(float(alpha), result.iterations, result.reached, result.collided, float(np.min(result.min_clearance)))


def summarise_run(
    method: str,
    scene: PaperScene,
    alpha: float,
    normalized: bool,
    budget: int,
    config: ReproductionConfig,
    cache: RunCache,
) -> RunSummary:
    """The summary of a run, from the cache when it was run before."""
    key = f"{method}:{scene.name}:{alpha!r}:{normalized}:{budget}"
    cached = cache.get(key)
    if cached is not None:
        return cached
    summary = _summarise(run_plan(method, scene, alpha, normalized, budget, config), alpha)
    cache.put(key, summary)
    return summary


def search_alpha(
    admissible: Callable[[float], bool],
    config: ReproductionConfig,
    alpha_max: float | None = None,
) -> tuple[float, bool]:
    """The largest step size for which ``admissible`` holds.

    A coarse scan from ``alpha_max`` down by ``grid_ratio`` finds the first
    admissible step size; ``refine_steps`` log-scale bisections between it and
    the next larger (inadmissible) one then push it up. Admissibility need not
    be monotone in :math:`\\alpha`; the search reports the largest admissible
    value it visits on that path.

    Returns:
        ``(alpha, found)``; when nothing on the grid is admissible, the smallest
        step size tried and ``False``.
    """
    grid = [a for a in config.alpha_grid() if alpha_max is None or a <= alpha_max]
    previous = None
    for alpha in grid:
        if admissible(alpha):
            low, high = alpha, previous
            if high is not None:
                for _ in range(config.refine_steps):
                    middle = float(np.sqrt(low * high))
                    if admissible(middle):
                        low = middle
                    else:
                        high = middle
            return low, True
        previous = alpha
    return grid[-1], False


def count_sign_changes(values: NDArray[np.float64]) -> int:
    """Sign flips in a sequence, ignoring exact zeros (the oscillation count of figs. 5-6)."""
    signs = np.sign(values)
    signs = signs[signs != 0]
    return int(np.count_nonzero(signs[1:] != signs[:-1]))


def find_settle_iteration(
    distance: NDArray[np.float64], window: int = SETTLE_WINDOW, progress: float = SETTLE_PROGRESS
) -> int | None:
    r"""The iteration from which the end effector stops getting closer to the goal.

    With the normalised steps of eqs. 7-9 an arm cannot stop: once it arrives it
    steps back and forth by :math:`\alpha`, and every joint's step changes sign
    nearly every iteration. Counting those flips as oscillation would measure how
    long the run went on after arriving, so Test 1 also counts them over the
    approach phase, the steps before the iteration this function returns.

    The rule works on the closest approach so far, :math:`b_k = \min_{j \le k} d_j`
    (the distance itself alternates by millimetres while the arm chatters). The
    settle iteration is the smallest :math:`s \le K - W` from which no window of
    :math:`W` iterations improves the closest approach by more than :math:`\delta`:

    .. math:: b_i - b_{i + W} \le \delta \quad \text{for every } s \le i \le K - W,

    where :math:`d` is ``distance``, :math:`K = \text{len}(d) - 1` the number of
    iterations, :math:`W` = ``window`` and :math:`\delta` = ``progress``. A run
    whose last full window still improves by more than :math:`\delta`, or that is
    shorter than one window, has not settled.

    Args:
        distance: ``(K + 1,)`` end-effector distance to the goal after each update,
            the start first [m].
        window: :math:`W` [iterations], at least 1.
        progress: :math:`\delta` [m], at least 0.

    Returns:
        :math:`s`, or ``None`` when the run has not settled.

    Raises:
        ValueError: If ``distance`` is not one-dimensional and finite, or
            ``window`` or ``progress`` is out of range.
    """
    distance = np.asarray(distance, dtype=np.float64)
    if distance.ndim != 1 or not np.all(np.isfinite(distance)):
        raise ValueError(f"distance must be a one-dimensional finite array, got shape {distance.shape}")
    if window < 1:
        raise ValueError(f"window must be at least 1, got {window}")
    if not progress >= 0.0:
        raise ValueError(f"progress must be at least 0, got {progress}")
    if len(distance) <= window:
        return None
    closest = np.minimum.accumulate(distance)  # (K + 1,) b_k, non-increasing
    improvement = closest[:-window] - closest[window:]  # (K - W + 1,) b_i - b_(i+W), i = 0 .. K - W
    improving = np.flatnonzero(improvement > progress)
    settle = int(improving[-1]) + 1 if len(improving) else 0
    return settle if settle < len(improvement) else None


def compute_last_link_distances(field_: PotentialField, path: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(k + 1, m)`` distance :math:`\\rho_{(n,j)}` of the last link to every obstacle along ``path`` [m]."""
    return np.array([field_.compute_obstacle_distances(q)[-1] for q in path])


def run_test1(config: ReproductionConfig, cache: RunCache, progress: Progress | None = None) -> dict[str, Test1Method]:
    """Test 1: Newton and gradient descent, normalised (eqs. 7-9), at one shared :math:`\\alpha`.

    The shared step size is the largest for which neither method enters a
    :math:`\\rho_0` zone during ``test1_iterations`` iterations.
    """

    def admissible(alpha: float) -> bool:
        for method in TEST1_METHODS:
            if progress:
                progress(f"test1 {method} alpha={alpha:.3g}")
            summary = summarise_run(method, TEST1, alpha, True, config.test1_iterations, config, cache)
            if summary.collided:
                return False
        return True

    alpha, _ = search_alpha(admissible, config)
    field_ = config.setup.make_field(TEST1)
    results = {}
    for method in TEST1_METHODS:
        if progress:
            progress(f"test1 {method} alpha={alpha:.3g} (chosen)")
        result = run_plan(method, TEST1, alpha, True, config.test1_iterations, config)
        distances = compute_last_link_distances(field_, result.path)
        settle = find_settle_iteration(result.distance_to_goal)
        first_joint = result.steps[:, 0]  # (k,) step i leads from configuration i to i + 1
        results[method] = Test1Method(
            alpha=alpha,
            min_reach_distance=float(distances.min() - config.setup.rho0),
            first_joint_sign_changes=count_sign_changes(first_joint),
            approach_sign_changes=count_sign_changes(first_joint[:settle]),
            settle_iteration=settle,
            iterations=result.iterations,
            reached=result.reached,
            collided=result.collided,
            result=result,
            last_link_distances=distances,
        )
        if progress:
            progress(f"test1 {method} done", done=True)
    return results


def run_test2(
    config: ReproductionConfig, cache: RunCache, normalized: bool = False, progress: Progress | None = None
) -> dict[str, Test2Method]:
    """Test 2: each method at its own largest :math:`\\alpha` that reaches the goal without entering a :math:`\\rho_0` zone.

    Args:
        config: The reproduction parameters.
        cache: Where finished runs are kept.
        normalized: Use the unit directions of eqs. 7-9 (as in Test 1) instead
            of each method's standard form (eq. 2 for Newton, fixed-step
            gradient descent, the heavy ball).
        progress: Told about every run.
    """
    results = {}
    for method in METHODS:
        budget = config.budget(method)
        trials: list[RunSummary] = []

        def admissible(alpha: float, method: str = method, budget: int = budget, trials: list[RunSummary] = trials) -> bool:
            if progress:
                progress(f"test2{' normalised' if normalized else ''} {method} alpha={alpha:.3g}")
            summary = summarise_run(method, TEST2, alpha, normalized, budget, config, cache)
            trials.append(summary)
            return summary.reached and not summary.collided

        alpha, found = search_alpha(admissible, config)
        if progress:
            progress(f"test2{' normalised' if normalized else ''} {method} alpha={alpha:.3g} (chosen)")
        result = run_plan(method, TEST2, alpha, normalized, budget, config)
        results[method] = Test2Method(
            alpha=alpha,
            iterations=result.iterations if result.reached else None,
            reached=result.reached,
            collided=result.collided,
            search=AlphaSearch(alpha, found, tuple(trials)),
            result=result,
        )
        if progress:
            progress(f"test2{' normalised' if normalized else ''} {method} done", done=True)
    return results
