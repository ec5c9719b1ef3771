"""``results.json`` and ``report.md``: our numbers beside the paper's (Tables 2 and 4), with the acceptance checks."""

from __future__ import annotations

import json
import platform
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from agents.reproduction.experiments import (
    CONFIG_REASONS,
    SETTLE_PROGRESS,
    SETTLE_WINDOW,
    ReproductionConfig,
    RunSummary,
    Test1Method,
    Test2Method,
)
from controllers.paper import PARAMETER_REASONS

#: The paper's figures (Tables 2 and 4).
PAPER_TABLE2 = {"newton": 0.0540, "gradient": 0.0356}
PAPER_TABLE4 = {"newton": 55, "gradient": 18073, "momentum": 7928}
NEWTON_MAX_ITERATIONS = 100
FIRST_ORDER_FACTOR = 10


def test1_json(results: dict[str, Test1Method]) -> dict[str, dict[str, Any]]:
    """The ``test1`` block of ``results.json``.

    ``first_joint_sign_changes`` counts over the whole run,
    ``first_joint_sign_changes_approach`` before ``settle_iteration``
    (``None``: the run never settled, and the two counts are equal).
    """
    return {
        method: {
            "min_reach_distance": r.min_reach_distance,
            "first_joint_sign_changes": r.first_joint_sign_changes,
            "first_joint_sign_changes_approach": r.approach_sign_changes,
            "settle_iteration": r.settle_iteration,
            "iterations": r.iterations,
            "collided": r.collided,
            "alpha": r.alpha,
        }
        for method, r in results.items()
    }


def test2_json(results: dict[str, Test2Method]) -> dict[str, dict[str, Any]]:
    """The ``test2`` block of ``results.json``."""
    return {
        method: {"iterations": r.iterations, "reached": r.reached, "collided": r.collided, "alpha": r.alpha}
        for method, r in results.items()
    }


def check_acceptance(
    test1: dict[str, Test1Method], test2: dict[str, Test2Method], budgets: dict[str, int]
) -> list[tuple[str, bool, str]]:
    """The issue's acceptance list, evaluated: ``(criterion, holds, evidence)`` rows.

    A first-order method that does not reach the goal within its budget counts
    as needing at least its budget.
    """
    newton = test2["newton"].iterations
    rows = [
        (
            f"Newton reaches Test 2's goal in at most {NEWTON_MAX_ITERATIONS} iterations",
            newton is not None and newton <= NEWTON_MAX_ITERATIONS,
            f"{newton} iterations" if newton is not None else "not reached",
        )
    ]
    for method in ("gradient", "momentum"):
        needed = test2[method].iterations
        lower = needed if needed is not None else budgets[method]
        holds = newton is not None and lower >= FIRST_ORDER_FACTOR * newton
        evidence = f"{needed} iterations" if needed is not None else f"not reached in {budgets[method]}"
        rows.append((f"{method} needs at least {FIRST_ORDER_FACTOR}x Newton's iterations", holds, evidence))
    rows.append(
        (
            "Test 1: Newton's minimum reach distance is larger than gradient descent's",
            test1["newton"].min_reach_distance > test1["gradient"].min_reach_distance,
            f"{test1['newton'].min_reach_distance:.4f} m vs {test1['gradient'].min_reach_distance:.4f} m",
        )
    )
    newton1, gradient1 = test1["newton"], test1["gradient"]
    rows.append(
        (
            "Test 1: Newton's first joint changes sign less often than gradient descent's while approaching the goal",
            newton1.approach_sign_changes < gradient1.approach_sign_changes,
            f"{newton1.approach_sign_changes:,} vs {gradient1.approach_sign_changes:,} "
            f"(whole run: {newton1.first_joint_sign_changes:,} vs {gradient1.first_joint_sign_changes:,})",
        )
    )
    collided = [r.collided for r in test1.values()] + [r.collided for r in test2.values()]
    rows.append(("No method enters a rho0 zone", not any(collided), "every step certified (controllers.sweep)"))
    return rows


def write_results_json(
    path: Path,
    config: ReproductionConfig,
    test1: dict[str, Test1Method],
    test2: dict[str, Test2Method],
    test2_normalized: dict[str, Test2Method],
    acceptance: list[tuple[str, bool, str]],
) -> Path:
    """``results.json``: the issue's ``test1``/``test2`` form, plus the normalised Test 2, parameters and checks."""
    document = {
        "test1": test1_json(test1),
        "test2": test2_json(test2),
        "test2_normalized": test2_json(test2_normalized),
        "parameters": {**asdict(config.setup), "damping": asdict(config.damping), **_scalar_config(config)},
        "acceptance": [{"criterion": c, "holds": h, "evidence": e} for c, h, e in acceptance],
    }
    path.write_text(json.dumps(document, indent=2) + "\n")
    return path


def _scalar_config(config: ReproductionConfig) -> dict[str, Any]:
    return {k: v for k, v in asdict(config).items() if k not in ("setup", "damping")}


def _format_iterations(value: int | None, budget: int) -> str:
    return f"{value:,}" if value is not None else f"not reached in {budget:,}"


def write_report(
    path: Path,
    config: ReproductionConfig,
    test1: dict[str, Test1Method],
    test2: dict[str, Test2Method],
    test2_normalized: dict[str, Test2Method],
    acceptance: list[tuple[str, bool, str]],
    figures: list[Path],
    sensitivity: list[dict[str, Any]] | None = None,
) -> Path:
    """``report.md``."""
    s = config.setup
    lines = [
        "# Reproduction of Safeea, Béarée and Neto (2020), Tests 1 and 2",
        "",
        "Generated by `newtonpf reproduce`. A 15-link planar arm (0.2 m links) starts upright and stretched and",
        "reaches for the goal among 10 circular obstacles. Every step of every run is certified against the",
        "obstacles' rho0 zones over the whole joint-space motion, not only at the configurations it lands on.",
        "",
        "## Acceptance",
        "",
        "| criterion | holds | evidence |",
        "|---|---|---|",
        *[f"| {c} | {'yes' if h else '**no**'} | {e} |" for c, h, e in acceptance],
        "",
        "## Test 1 (Table 2, figs. 2-8)",
        "",
        f"Newton and gradient descent in the normalised form of eqs. 7-9, both at alpha = {test1['newton'].alpha:.4g} rad:",
        f"the largest step size for which neither enters a rho0 zone in {config.test1_iterations:,} iterations.",
        "",
        "| method | min reach distance rho(15,j) - rho0 [m] | paper [m] | first-joint sign changes, approach phase "
        "| settles at iteration | first-joint sign changes, whole run | iterations | reached goal |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for method, r in test1.items():
        settle = f"{r.settle_iteration:,}" if r.settle_iteration is not None else "does not settle"
        lines.append(
            f"| {method} | {r.min_reach_distance:.4f} | {PAPER_TABLE2[method]:.4f} | {r.approach_sign_changes:,} | {settle} | "
            f"{r.first_joint_sign_changes:,} | {r.iterations:,} | {'yes' if r.reached else 'no'} |"
        )
    lines += [
        "",
        "The sign changes are those of the first joint's step (figs. 5-6). With a normalised step the arm cannot",
        "stop: once it arrives it steps back and forth by alpha, and the step changes sign nearly every iteration. So",
        "the acceptance check counts them over the approach phase, the steps before the run settles. With b_k the",
        "closest the end effector has come to the goal up to iteration k, the run settles at the first iteration s",
        f"after which no window of {SETTLE_WINDOW} iterations brings b more than {SETTLE_PROGRESS * 1e3:g} mm closer",
        f"(b_i - b_(i+{SETTLE_WINDOW}) <= {SETTLE_PROGRESS * 1e3:g} mm for every i >= s); a run that still gets closer in",
        "its last window has not settled, and its approach phase is the whole run (`find_settle_iteration` in",
        "`agents/reproduction/experiments.py`).",
        *_unsettled_notes(test1),
        "",
        "## Test 2 (Table 4, fig. 9)",
        "",
        "Each method in its standard form (Newton: eq. 2, q <- q - alpha (|H| + lambda I)^-1 g; gradient descent with a",
        "fixed step size, q <- q - alpha g; the heavy ball v <- beta v - alpha g, q <- q + v), each at the largest",
        "alpha that reaches the goal (0.02 m) without entering a rho0 zone.",
        "",
        _test2_table(test2, config),
        "",
        "The same test with the unit directions of eqs. 7-9 (momentum on the unit gradient), since the paper",
        "defines alpha as the step of eq. 7 in Test 1 and does not say which form Test 2 used:",
        "",
        _test2_table(test2_normalized, config),
        "",
        "### Step-size searches (standard forms)",
        "",
    ]
    for method, search in ((m, r.search) for m, r in test2.items()):
        trials = ", ".join(f"{t.alpha:.3g}: {_outcome(t)}" for t in search.trials)
        lines.append(f"- **{method}**: {trials}.")
    lines += [
        "",
        "Admissibility is not monotone in alpha: a slightly smaller step can still cut through a rho0 zone.",
        "",
        "## Parameters",
        "",
        "| parameter | value | why |",
        "|---|---|---|",
    ]
    for name, reason in PARAMETER_REASONS.items():
        lines.append(f"| {name} | {getattr(s, name):g} | {reason} |")
    damping = f"max {config.damping.max_damping:g} m^2, threshold {config.damping.singular_threshold:g} m^2"
    lines.append(f"| damping | {damping} | {CONFIG_REASONS['damping']} |")
    for name in ("momentum", "test1_iterations", "newton_budget", "first_order_budget"):
        lines.append(f"| {name} | {getattr(config, name):g} | {CONFIG_REASONS[name]} |")
    lines.append(f"| alpha search | {config.alpha_max:g} down to {config.alpha_min:g} | {CONFIG_REASONS['alpha search']} |")
    lines += [
        "",
        "Newton's Hessian can be indefinite near obstacles; the step uses |H| (same eigenvectors, absolute",
        "eigenvalues), which equals H wherever H is positive semi-definite (see `controllers/newton.py`).",
        "",
    ]
    if sensitivity:
        lines += _sensitivity_section(sensitivity)
    lines += ["## Figures", "", *[f"![{p.stem}]({p.name})" for p in figures], ""]
    lines += [
        "## Environment",
        "",
        f"Python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}.",
        "",
    ]
    path.write_text("\n".join(lines))
    return path


def _unsettled_notes(test1: dict[str, Test1Method]) -> list[str]:
    # Why a method has no settle iteration: how much closer its last window still brought it.
    notes = []
    for method, r in test1.items():
        distance = r.result.distance_to_goal
        if r.settle_iteration is None and len(distance) > SETTLE_WINDOW:
            closest = np.minimum.accumulate(distance)
            gained = (closest[-SETTLE_WINDOW - 1] - closest[-1]) * 1e3
            notes.append(
                f"{method} does not settle: its last {SETTLE_WINDOW} iterations still brought it {gained:.1f} mm closer "
                f"(to {distance[-1]:.3f} m)."
            )
    return ["", *notes] if notes else []


def _outcome(trial: RunSummary) -> str:
    if trial.collided:
        return "collided"
    return f"reached in {trial.iterations:,}" if trial.reached else "no goal"


def _test2_table(results: dict[str, Test2Method], config: ReproductionConfig) -> str:
    rows = ["| method | iterations | paper | alpha | reached | entered rho0 |", "|---|---|---|---|---|---|"]
    for method, r in results.items():
        rows.append(
            f"| {method} | {_format_iterations(r.iterations, config.budget(method))} | {PAPER_TABLE4[method]:,} | "
            f"{r.alpha:.4g} | {'yes' if r.reached else 'no'} | {'yes' if r.collided else 'no'} |"
        )
    return "\n".join(rows)


def _sensitivity_section(rows: list[dict[str, Any]]) -> list[str]:
    lines = [
        "## Sensitivity to the parameters the paper does not give",
        "",
        'Test 2 (standard forms) with one parameter set per row; iterations to the goal ("-": not reached in budget).',
        "",
        "| rho1 [m] | k_rep | lambda_max [m^2] | newton | gradient | momentum |",
        "|---|---|---|---|---|---|",
    ]
    for row in rows:
        cells = [f"{row[m]:,}" if row[m] is not None else "-" for m in ("newton", "gradient", "momentum")]
        lines.append(f"| {row['rho1']:g} | {row['repulsion_gain']:g} | {row['max_damping']:g} | " + " | ".join(cells) + " |")
    return [*lines, ""]
