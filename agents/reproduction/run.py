"""``newtonpf reproduce``: run both tests, write the report, the JSON and the figures."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from agents.reproduction import figures
from agents.reproduction.experiments import (
    METHODS,
    TEST1_METHODS,
    Progress,
    ReproductionConfig,
    RunCache,
    run_test1,
    run_test2,
    warm_up_kernels,
)
from agents.reproduction.report import check_acceptance, write_report, write_results_json
from controllers.newton import DampingParams
from controllers.paper import TEST1, TEST2

#: The parameter grid of ``--sensitivity``: the values the paper leaves open.
SENSITIVITY_GRID = {"rho1": (0.05, 0.1, 0.15), "repulsion_gain": (1e-5, 1e-4), "max_damping": (0.01, 1.0)}


def count_experiments(sensitivity: bool) -> int:
    """Experiments :func:`reproduce` runs, the total of its progress bar.

    One per Test 1 method, one per method in each form of Test 2, and with
    ``sensitivity`` one per method and parameter set of :data:`SENSITIVITY_GRID`
    (each also costs the runs of its step-size search, which are not known in
    advance and show in the bar's postfix).
    """
    grid = math.prod(len(values) for values in SENSITIVITY_GRID.values()) if sensitivity else 0
    return len(TEST1_METHODS) + 2 * len(METHODS) + grid * len(METHODS)


def run_sensitivity(config: ReproductionConfig, cache: RunCache, progress: Progress | None = None) -> list[dict[str, Any]]:
    """Test 2 iterations for every combination of :data:`SENSITIVITY_GRID`."""
    rows = []
    for rho1, gain, damping in itertools.product(*SENSITIVITY_GRID.values()):
        setup = dataclasses.replace(config.setup, rho1=rho1, repulsion_gain=gain)
        variant = dataclasses.replace(config, setup=setup, damping=DampingParams(damping, damping))
        results = run_test2(variant, cache, progress=progress)
        rows.append(
            {"rho1": rho1, "repulsion_gain": gain, "max_damping": damping, **{m: r.iterations for m, r in results.items()}}
        )
    return rows


def reproduce(
    out: Path,
    config: ReproductionConfig | None = None,
    *,
    make_figures: bool = True,
    sensitivity: bool = False,
    show_progress: bool = True,
) -> dict[str, Any]:
    """Run Test 1 and Test 2 and write ``report.md``, ``results.json`` and the figures into ``out``.

    Finished runs are cached in ``out/cache``: an interrupted call, run again,
    resumes where it stopped.

    Returns:
        The paths written and the acceptance rows.
    """
    config = ReproductionConfig() if config is None else config
    out.mkdir(parents=True, exist_ok=True)
    cache = RunCache(out / "cache", config)
    with tqdm(desc="reproduce", total=count_experiments(sensitivity), unit="experiment", disable=not show_progress) as bar:

        def progress(message: str, *, done: bool = False) -> None:
            bar.set_postfix_str(message)
            if done:
                bar.update(1)

        # numba compiles on first use (cache=True in controllers/_jit.py keeps it on disk), which would otherwise
        # look like a hang in the first run.
        bar.set_postfix_str("compiling numba kernels (first run only; later runs load them)")
        warm_up_kernels(config)
        test1 = run_test1(config, cache, progress)
        test2 = run_test2(config, cache, progress=progress)
        test2_normalized = run_test2(config, cache, normalized=True, progress=progress)
        grid = run_sensitivity(config, cache, progress) if sensitivity else None
        budgets = {m: config.budget(m) for m in test2}
        acceptance = check_acceptance(test1, test2, budgets)
        written: list[Path] = []
        if make_figures:
            bar.set_postfix_str("writing figures")
            s = config.setup
            written += [
                figures.plot_test1_arms(s, TEST1, test1, out / "test1_arms.png"),
                figures.plot_joint_angles(test1, out / "test1_joint_angles.png"),
                figures.plot_first_joint(test1, out / "test1_first_joint.png"),
                figures.plot_last_link_distances(test1, s.rho0, out / "test1_last_link_distances.png"),
                figures.plot_test2_timeline(s, TEST2, test2, out / "test2_timeline.png"),
                figures.plot_test2_convergence(test2, out / "test2_convergence.png"),
                figures.animate_test2(s, TEST2, test2, out / "test2.gif"),
            ]
    results_path = write_results_json(out / "results.json", config, test1, test2, test2_normalized, acceptance)
    report_path = write_report(out / "report.md", config, test1, test2, test2_normalized, acceptance, written, grid)
    return {"report": report_path, "results": results_path, "figures": written, "acceptance": acceptance}
