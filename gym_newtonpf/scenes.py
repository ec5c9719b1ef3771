"""Reaching tasks as data: a goal, obstacles and a start configuration.

A :class:`Scene` is everything an episode needs beyond the arm. The paper's two
tests are fixed scenes (:func:`paper_scene`); random scenes come from
:mod:`gym_newtonpf.scene_sampler`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers._validation import as_finite_array
from controllers.paper import PAPER_SCENES, PAPER_SETUP
from controllers.shapes import Obstacle, check_obstacles


@dataclass(frozen=True, eq=False)
class Scene:
    """One reaching task.

    Attributes:
        name: ``"test1"``, ``"test2"`` or ``"random-<difficulty>"``.
        goal: ``(3,)`` goal position of the end effector [m].
        obstacles: The obstacles, in world coordinates.
        start: ``(n,)`` start configuration [rad].
    """

    name: str
    goal: NDArray[np.float64]
    obstacles: tuple[Obstacle, ...]
    start: NDArray[np.float64]

    def __post_init__(self) -> None:
        object.__setattr__(self, "goal", as_finite_array("goal", self.goal, (3,)))
        object.__setattr__(self, "obstacles", check_obstacles(self.obstacles))
        object.__setattr__(self, "start", as_finite_array("start", self.start, (None,)))

    def with_start(self, start: ArrayLike) -> Scene:
        """The same scene from another start configuration [rad]."""
        return Scene(self.name, self.goal, self.obstacles, np.asarray(start, dtype=np.float64))


def paper_scene(name: str, n_links: int) -> Scene:
    """Test 1 or Test 2 of the paper (Tables 1 and 3) with :data:`~controllers.paper.PAPER_SETUP`'s circles, from upright.

    Raises:
        ValueError: If ``name`` is not ``"test1"`` or ``"test2"``.
    """
    if name not in PAPER_SCENES:
        raise ValueError(f"scene must be one of {sorted(PAPER_SCENES)} or 'random', got {name!r}")
    table = PAPER_SCENES[name]
    return Scene(name, np.array([*table.goal, 0.0]), PAPER_SETUP.make_obstacles(table), np.zeros(n_links))
