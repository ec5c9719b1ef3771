"""Time one full Newton update: kinematics, every distance, gradient, Hessian and the solve.

Usage::

    python benchmarks/controller_step.py --json OUT.json

Cases: the paper's Test 2 scene (15 links, 10 obstacles; key ``n15_m10``), timed at
the configurations of its Newton path, and a grid of planar arms with
``n in {7, 15, 30, 60, 100}`` links and ``m in {1, 10, 50}`` circular obstacles
placed around the arm, timed at random collision-free configurations (seeded).
The grid's 15-link, 10-obstacle cell is the Test 2 scene itself.

It also times the analytic Hessian (eq. 3) against a finite-difference Hessian of
the same potential: central differences of the analytic gradient, the cheapest
finite-difference Hessian (2n gradient evaluations).

Each figure is the median over configurations and repeats of the mean time per
call, in microseconds, on one core (the process is pinned to one CPU and BLAS to
one thread). The JSON form is::

    {"newton_step_us": {"n15_m10": float, "n7_m1": float, ...},
     "gradient_step_us": {...},
     "analytic_vs_fd_hessian_speedup": float,
     "analytic_vs_fd_value_hessian_speedup": float,
     "machine": {...}}

Targets (issue 2): ``newton_step_us["n15_m10"] <= 50`` and a speedup of at least 20.
"""

from __future__ import annotations

import os

# One core, one BLAS thread: set before numpy loads its BLAS.
for variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(variable, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from _machine import machine  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from controllers import GradientController, NewtonController, PotentialField, Sphere, forward_kinematics, plan, planar_arm  # noqa: E402
from controllers.paper import PAPER_SETUP, TEST2  # noqa: E402

LINKS = (7, 15, 30, 60, 100)
OBSTACLES = (1, 10, 50)
CONFIGURATIONS = 20


def time_call(function: Callable[[], object], repeats: int, number: int) -> list[float]:
    """Mean microseconds per call of ``function``, for each of ``repeats`` batches of ``number`` calls."""
    function()  # warm up (and compile, the first time)
    times = []
    for _ in range(repeats):
        start = time.perf_counter_ns()
        for _ in range(number):
            function()
        times.append((time.perf_counter_ns() - start) / number / 1e3)
    return times


def paper_case() -> tuple[PotentialField, list[NDArray[np.float64]]]:
    """The Test 2 scene, at configurations spread along Newton's path to its goal."""
    field = PAPER_SETUP.make_field(TEST2)
    path = plan(NewtonController(field, 0.2), PAPER_SETUP.start_configuration(), max_iterations=500).path
    indices = np.linspace(0, len(path) - 1, CONFIGURATIONS).round().astype(int)
    return field, [path[i] for i in indices]


def grid_case(n: int, m: int, seed: int) -> tuple[PotentialField, list[NDArray[np.float64]]]:
    """A planar ``n``-link arm (0.2 m links) among ``m`` circles of radius 0.05 m, and clear configurations near a curl.

    Each circle sits beside a random link of a reference curl, 0.07 to 0.15 m from it: clear of the forbidden
    zone and inside the influence distance, so that the timed updates have active pairs.
    """
    rng = np.random.default_rng(seed)
    chain = planar_arm(n, 0.2)
    reference_q = rng.normal(scale=1.2 / n, size=n)  # a gentle curl, whatever n
    reference = forward_kinematics(chain, reference_q)
    obstacles: list[Sphere] = []
    while len(obstacles) < m:
        link = int(rng.integers(1, n))
        start, end = reference.link_segments[link, 0, :2], reference.link_segments[link, 1, :2]
        along = start + rng.uniform() * (end - start)
        side = np.array([-(end - start)[1], (end - start)[0]]) / np.linalg.norm(end - start)
        candidate = Sphere(np.r_[along + rng.choice([-1.0, 1.0]) * rng.uniform(0.12, 0.2) * side, 0.0], 0.05)
        trial = PotentialField(chain, reference.ee_position, (*obstacles, candidate), PAPER_SETUP.potential_params)
        if trial.evaluate(reference_q, with_gradient=False).violation is None:
            obstacles.append(candidate)
    field = PotentialField(chain, np.r_[0.7 * reference.ee_position[:2], 0.0], tuple(obstacles), PAPER_SETUP.potential_params)
    configurations: list[NDArray[np.float64]] = []
    while len(configurations) < CONFIGURATIONS:
        q = reference_q + rng.normal(scale=0.02, size=n)
        if field.evaluate(q, with_gradient=False).violation is None:
            configurations.append(q)
    return field, configurations


def measure(field: PotentialField, configurations: list[NDArray[np.float64]], number: int) -> dict[str, float]:
    """Median microseconds of a Newton and a gradient update over ``configurations``."""
    newton, gradient = NewtonController(field, 0.1), GradientController(field, 1e-4)
    newton_times: list[float] = []
    gradient_times: list[float] = []
    for q in configurations:
        newton_times += time_call(lambda q=q: newton.compute_step(q), repeats=3, number=number)
        gradient_times += time_call(lambda q=q: gradient.compute_step(q), repeats=3, number=number)
    return {"newton": statistics.median(newton_times), "gradient": statistics.median(gradient_times)}


def fd_gradient_hessian(field: PotentialField, q: NDArray[np.float64], h: float = 1e-6) -> NDArray[np.float64]:
    """Central differences of the analytic gradient: 2n gradient evaluations."""
    columns = []
    for j in range(q.size):
        step = np.zeros_like(q)
        step[j] = h
        plus = field.evaluate(q + step, with_hessian=False).gradient
        minus = field.evaluate(q - step, with_hessian=False).gradient
        columns.append((plus - minus) / (2.0 * h))
    return np.array(columns).T


def fd_value_hessian(field: PotentialField, q: NDArray[np.float64], h: float = 1e-4) -> NDArray[np.float64]:
    """Second central differences of the potential value: 4 evaluations per entry of the upper triangle."""
    n = q.size
    hessian = np.empty((n, n))
    eye = np.eye(n) * h
    for i in range(n):
        for j in range(i, n):
            value = (
                field.compute_potential(q + eye[i] + eye[j])
                - field.compute_potential(q + eye[i] - eye[j])
                - field.compute_potential(q - eye[i] + eye[j])
                + field.compute_potential(q - eye[i] - eye[j])
            ) / (4.0 * h * h)
            hessian[i, j] = hessian[j, i] = value
    return hessian


def hessian_speedups(field: PotentialField, configurations: list[NDArray[np.float64]]) -> tuple[float, float]:
    """Median ratios (finite-difference time / analytic time) over ``configurations``."""
    gradient_ratios, value_ratios = [], []
    for q in configurations:
        analytic = statistics.median(time_call(lambda q=q: field.evaluate(q), repeats=3, number=200))
        by_gradient = statistics.median(time_call(lambda q=q: fd_gradient_hessian(field, q), repeats=3, number=10))
        by_value = statistics.median(time_call(lambda q=q: fd_value_hessian(field, q), repeats=1, number=2))
        gradient_ratios.append(by_gradient / analytic)
        value_ratios.append(by_value / analytic)
    return statistics.median(gradient_ratios), statistics.median(value_ratios)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, required=True, help="where to write the figures")
    parser.add_argument("--quick", action="store_true", help="fewer calls per configuration (for a smoke run)")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    number = 20 if args.quick else 300

    newton: dict[str, float] = {}
    gradient: dict[str, float] = {}
    paper_field, paper_configurations = paper_case()
    for n in LINKS:
        for m in OBSTACLES:
            key = f"n{n}_m{m}"
            field, configurations = (
                (paper_field, paper_configurations) if (n, m) == (15, 10) else grid_case(n, m, seed=1000 * n + m)
            )
            figures = measure(field, configurations, max(5, number // max(1, n // 15)))
            newton[key], gradient[key] = figures["newton"], figures["gradient"]
            print(f"{key:>10}: newton {newton[key]:9.1f} us   gradient {gradient[key]:9.1f} us", flush=True)
    by_gradient, by_value = hessian_speedups(paper_field, paper_configurations[:: 4 if args.quick else 2])
    print(f"analytic Hessian vs finite differences of the gradient: {by_gradient:.1f}x; of the value: {by_value:.0f}x")
    document = {
        "newton_step_us": newton,
        "gradient_step_us": gradient,
        "analytic_vs_fd_hessian_speedup": by_gradient,
        "analytic_vs_fd_value_hessian_speedup": by_value,
        "machine": machine(pinned_cpus=1),
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(document, indent=2) + "\n")


if __name__ == "__main__":
    main()
