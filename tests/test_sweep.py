"""Certified motion between configurations: no step cuts through a forbidden zone."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from conftest import random_chain
from controllers import (
    GradientController,
    NewtonController,
    PotentialField,
    PotentialParams,
    RepulsionParams,
    Sphere,
    forward_kinematics,
    plan,
    planar_arm,
)
from controllers.paper import PAPER_SETUP, TEST1, TEST2
from controllers.sweep import compute_sweep_radii, find_sweep_entry


@pytest.mark.parametrize("n", [2, 7, 15])
def test_sweep_bound_exceeds_the_travel_of_every_link_point(rng: np.random.Generator, n: int) -> None:
    chain = random_chain(rng, n, link_radius=0.0)
    radii = compute_sweep_radii(chain)
    assert np.all(np.tril(radii, -1) == 0.0)
    for _ in range(10):
        q, step = rng.uniform(-np.pi, np.pi, n), rng.normal(scale=0.5, size=n)
        bounds = np.abs(step) @ radii  # (n,): one speed bound per link
        samples = np.array([forward_kinematics(chain, q + t * step).link_segments for t in np.linspace(0.0, 1.0, 400)])
        # Endpoints and midpoints of every link; the travel is the length of each point's polyline.
        points = np.concatenate([samples, samples.mean(axis=2, keepdims=True)], axis=2)
        travel = np.linalg.norm(np.diff(points, axis=0), axis=-1).sum(axis=0)  # (n, 3 points)
        assert np.all(travel.max(axis=1) <= bounds)


def test_a_step_that_jumps_over_an_obstacle_is_caught() -> None:
    # One 1 m link swinging from -0.5 rad to +0.5 rad through a small obstacle straight ahead.
    field = PotentialField(
        planar_arm(1, 1.0),
        np.array([0.0, 2.0, 0.0]),
        (Sphere(np.array([0.0, 0.8, 0.0]), 0.02),),
        PotentialParams(obstacles=RepulsionParams(1e-6, 0.01, 0.05)),
    )
    start, step = np.array([-0.5]), np.array([1.0])
    assert field.evaluate(start).min_clearance > 0.3 and field.evaluate(start + step).min_clearance > 0.3
    entry = find_sweep_entry(field, start, step, compute_sweep_radii(field.chain), field.evaluate(start).min_clearance)
    assert entry is not None and 0.3 < entry < 0.5
    assert (
        find_sweep_entry(field, start, 0.1 * step, compute_sweep_radii(field.chain), field.evaluate(start).min_clearance) is None
    )


def dense_min_clearance(field: PotentialField, path: np.ndarray, samples: int = 20) -> float:
    """Independent check: the smallest clearance over ``samples`` points inside every step of ``path``."""
    worst = np.inf
    for q0, q1 in itertools.pairwise(path):
        for t in np.linspace(0.0, 1.0, samples + 1)[1:]:
            worst = min(worst, field.evaluate(q0 + t * (q1 - q0), with_gradient=False).min_clearance)
    return worst


@pytest.mark.parametrize("scene", [TEST1, TEST2], ids=["test1", "test2"])
def test_no_certified_step_enters_a_forbidden_zone_in_the_paper_scenes(scene) -> None:  # type: ignore[no-untyped-def]
    field = PAPER_SETUP.make_field(scene)
    makers = {
        "newton": lambda alpha: NewtonController(field, alpha),
        "newton normalised": lambda alpha: NewtonController(field, alpha / 5, normalized=True),
        "gradient normalised": lambda alpha: GradientController(field, alpha / 20, normalized=True),
    }
    clear = collided = 0
    for make in makers.values():
        for alpha in (0.4, 0.2, 0.1, 0.05):
            result = plan(make(alpha), PAPER_SETUP.start_configuration(), max_iterations=300)
            if result.collided:
                collided += 1
                continue
            clear += 1
            assert dense_min_clearance(field, result.path) > 0.0
    assert clear > 0 and collided > 0  # both outcomes occurred, so the check had something to confirm
