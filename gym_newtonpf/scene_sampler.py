"""Random reaching scenes at three difficulty levels, drawn only from a seeded generator.

Geometry scales with the arm length :math:`L` (3 m for the paper's 15 links of
0.2 m), so the same difficulty means the same thing for any ``n_links``. The
base sits at the origin and the arm starts upright along :math:`+y`.

**How a scene is drawn** (:func:`sample_scene`):

1. the goal, uniformly in the goal region (:math:`|x| \\le 0.25 L`,
   :math:`0.05 L \\le y \\le 0.5 L`: the paper's goals are at (0.12 L, 0.07 L) and
   (0.13 L, 0.37 L));
2. ``n_near_path`` circles beside the straight line from the base to the goal
   (the region any reaching configuration must cross), at a surface gap from it
   drawn from ``near_gap``;
3. ``n_near_start`` circles beside the upright start, at the same kind of gap;
4. the rest uniformly in the obstacle region, the arm's upper workspace
   (:math:`|x| \\le 0.3 L`, :math:`0.1 L \\le y \\le 0.6 L`; the paper's circles lie in
   :math:`-0.05 L \\le x \\le 0.2 L`, :math:`0.1 L \\le y \\le 0.5 L`).

A circle is redrawn (up to :data:`PLACEMENT_ATTEMPTS` times) when it comes within
2 cm of another circle, within ``start_margin`` of the upright arm's forbidden
zone, or within ``goal_clearance`` of the goal.

**Every scene is checked before use:** the start is clear of every
:math:`\\rho_0` zone, the goal lies within 0.9 L of the base and clear of every
circle, and at least one collision-free configuration reaches the goal, found by
damped-least-squares IK from :data:`IK_STARTS` seeded starts. A scene that fails
any check is discarded and the whole draw starts again, up to
:data:`SCENE_ATTEMPTS` times (a :class:`RuntimeError` after that has never been
seen for the built-in difficulties).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controllers.chain import SerialChain
from controllers.field import PotentialField
from controllers.ik import solve_ik_kernel
from controllers.kinematics import chain_arrays, forward_kinematics
from controllers.potentials.params import PotentialParams
from controllers.shapes import Sphere
from gym_newtonpf.scenes import Scene

PLACEMENT_ATTEMPTS = 100
SCENE_ATTEMPTS = 100
IK_STARTS = 16
#: Smallest surface gap [m] between two circles.
OBSTACLE_SPACING = 0.02


@dataclass(frozen=True)
class Difficulty:
    """How cluttered a random scene is.

    Attributes:
        name: ``"easy"``, ``"medium"`` or ``"hard"``.
        n_obstacles: Circles in total.
        radii: The circle radii [m] to choose from, uniformly. A few discrete values
            rather than a continuum, so that the environment can reuse its
            PyBullet bodies across episodes (creating one costs a millisecond).
        n_near_start: Circles beside the upright start.
        n_near_path: Circles beside the line from the base to the goal.
        near_gap: ``(low, high)`` surface gap [m] of a "near" circle to what it is near.
        start_margin: Smallest gap [m] between the start's forbidden zones and the arm.
        goal_clearance: Smallest surface distance [m] from the goal to a circle.
    """

    name: str
    n_obstacles: int
    radii: tuple[float, ...]
    n_near_start: int
    n_near_path: int
    near_gap: tuple[float, float]
    start_margin: float = 0.02
    goal_clearance: float = 0.05


DIFFICULTIES = {
    "easy": Difficulty("easy", 4, (0.04, 0.045, 0.05), n_near_start=0, n_near_path=1, near_gap=(0.06, 0.15)),
    # Like the paper's scenes: ten 5 cm circles around the upper workspace, some beside the start and the way.
    "medium": Difficulty("medium", 10, (0.05,), n_near_start=2, n_near_path=3, near_gap=(0.04, 0.12)),
    "hard": Difficulty("hard", 16, (0.05, 0.055, 0.06, 0.065, 0.07), n_near_start=3, n_near_path=7, near_gap=(0.03, 0.10)),
}


def check_difficulty(difficulty: str) -> Difficulty:
    """The :class:`Difficulty` called ``difficulty``, or ``ValueError`` listing the valid names."""
    if not isinstance(difficulty, str) or difficulty not in DIFFICULTIES:
        raise ValueError(f"difficulty must be one of {sorted(DIFFICULTIES)}, got {difficulty!r}")
    return DIFFICULTIES[difficulty]


def sample_scene(
    rng: np.random.Generator,
    chain: SerialChain,
    difficulty: Difficulty,
    params: PotentialParams,
    n_obstacles: int | None = None,
) -> Scene:
    """Draw a checked random scene (the module docstring gives the procedure).

    Args:
        rng: The only source of randomness.
        chain: A planar arm with its base at the origin, upright at :math:`q = 0`.
        difficulty: The difficulty level.
        params: The potential terms; :math:`\\rho_0` decides what is clear.
        n_obstacles: Overrides ``difficulty.n_obstacles`` (the near counts shrink to fit).

    Raises:
        RuntimeError: If no valid scene is found in :data:`SCENE_ATTEMPTS` draws.
    """
    count = difficulty.n_obstacles if n_obstacles is None else n_obstacles
    for _ in range(SCENE_ATTEMPTS):
        scene = _draw(rng, chain, difficulty, params, count)
        if scene is not None and _reachable_without_collision(rng, chain, scene, params):
            return scene
    raise RuntimeError(
        f"no valid {difficulty.name} scene with {count} obstacles in {SCENE_ATTEMPTS} draws for an arm of reach "
        f"{float(chain.link_lengths.sum()):g} m: the arm is too short for the scene, or the scene too full"
    )


def _draw(
    rng: np.random.Generator, chain: SerialChain, difficulty: Difficulty, params: PotentialParams, count: int
) -> Scene | None:
    # Plain floats in the 2-D plane: this runs at every reset, and numpy calls on 2-vectors cost more than the maths.
    length = float(chain.link_lengths.sum())
    start = np.zeros(chain.n_joints)
    goal = (rng.uniform(-0.25, 0.25) * length, rng.uniform(0.05, 0.5) * length)
    if math.hypot(*goal) > 0.9 * length:
        return None
    tip = forward_kinematics(chain, start).ee_position
    upright = ((0.0, 0.0), (float(tip[0]), float(tip[1])))  # the start is one straight segment from the base
    link_radius = float(chain.link_radii.max())
    near_path = min(difficulty.n_near_path, count)
    near_start = min(difficulty.n_near_start, count - near_path)
    circles: list[tuple[float, float, float]] = []
    for index in range(count):
        for _ in range(PLACEMENT_ATTEMPTS):
            radius = float(difficulty.radii[rng.integers(len(difficulty.radii))])
            if index < near_path:
                x, y = _beside_segment(rng, ((0.0, 0.0), goal), (0.15, 0.9), radius, difficulty.near_gap)
            elif index < near_path + near_start:
                x, y = _beside_segment(rng, upright, (0.1, 0.5), radius + link_radius, difficulty.near_gap)
            else:
                x, y = rng.uniform(-0.3, 0.3) * length, rng.uniform(0.1, 0.6) * length
            if _placeable((x, y, radius), circles, goal, upright, link_radius, difficulty, params):
                circles.append((x, y, radius))
                break
        else:
            return None
    obstacles = tuple(Sphere(np.array([x, y, 0.0]), r) for x, y, r in circles)
    return Scene(f"random-{difficulty.name}", np.array([*goal, 0.0]), obstacles, start)


Segment = tuple[tuple[float, float], tuple[float, float]]


def _beside_segment(
    rng: np.random.Generator, segment: Segment, along: tuple[float, float], radius: float, gap: tuple[float, float]
) -> tuple[float, float]:
    """A circle centre beside ``segment``: at a random fraction ``along`` it, offset sideways by ``radius + gap``."""
    (ax, ay), (bx, by) = segment
    length = math.hypot(bx - ax, by - ay)
    side = 1.0 if rng.random() < 0.5 else -1.0
    t = rng.uniform(*along)
    offset = side * (radius + rng.uniform(*gap)) / length
    return ax + t * (bx - ax) - offset * (by - ay), ay + t * (by - ay) + offset * (bx - ax)


def _distance_to_segment(x: float, y: float, segment: Segment) -> float:
    (ax, ay), (bx, by) = segment
    dx, dy = bx - ax, by - ay
    t = min(1.0, max(0.0, ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy)))
    return math.hypot(x - ax - t * dx, y - ay - t * dy)


def _placeable(
    circle: tuple[float, float, float],
    others: list[tuple[float, float, float]],
    goal: tuple[float, float],
    upright: Segment,
    link_radius: float,
    difficulty: Difficulty,
    params: PotentialParams,
) -> bool:
    x, y, radius = circle
    for ox, oy, other_radius in others:
        if math.hypot(x - ox, y - oy) < radius + other_radius + OBSTACLE_SPACING:
            return False
    if math.hypot(x - goal[0], y - goal[1]) < radius + difficulty.goal_clearance:
        return False
    clearance = _distance_to_segment(x, y, upright) - radius - link_radius - params.obstacles.rho0
    return clearance >= difficulty.start_margin


def _reachable_without_collision(rng: np.random.Generator, chain: SerialChain, scene: Scene, params: PotentialParams) -> bool:
    return goal_configuration(rng, chain, scene, params) is not None


def goal_configuration(
    rng: np.random.Generator, chain: SerialChain, scene: Scene, params: PotentialParams
) -> NDArray[np.float64] | None:
    r"""A collision-free configuration [rad], ``(n,)``, that puts the end effector within 1 cm of the goal, or ``None``.

    Multi-start IK: damped least squares to the goal (no obstacles) from :data:`IK_STARTS` random starts drawn from
    ``rng``, from gently to strongly curled, each solution checked against every :math:`\rho_0` zone; the first
    clear one is returned. Every scene passes this check before use (:func:`sample_scene`); joint limits are not
    checked.
    """
    cluttered = PotentialField(chain, scene.goal, scene.obstacles, params)
    arrays = chain_arrays(chain)
    # The compiled IK loop is called directly: every argument is already checked, and this runs at every reset.
    for spread in np.linspace(0.05, 0.8, IK_STARTS):
        q0 = rng.normal(scale=spread, size=chain.n_joints)
        q, _, error = solve_ik_kernel(q0, *arrays, scene.goal, 0.01, 0.5, 0.01, 200)
        if error <= 0.01 and cluttered.evaluate(q, with_gradient=False).violation is None:
            return np.asarray(q, dtype=np.float64)
    return None
