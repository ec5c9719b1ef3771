"""The paper's test scenes (Tables 1 and 3) and the parameters it leaves open.

Safeea, Béarée and Neto (2020) give the obstacle and goal coordinates of their
two tests but not the obstacle size, the repulsion radii, the gains or the
damping. :data:`PAPER_SETUP` states our choices; each field documents why.

The extracted text of Table 1 reads obstacle 1 as "(0.17,03)"; (0.17, 0.3) is
meant (the paper's README in ``shared/paper`` records the same reading).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controllers.chain import SerialChain, planar_arm
from controllers.field import PotentialField
from controllers.potentials.params import AttractionParams, PotentialParams, RepulsionParams
from controllers.shapes import Sphere


@dataclass(frozen=True)
class PaperScene:
    """One of the paper's tables: a goal and ten circular obstacles in the plane.

    Attributes:
        name: ``"test1"`` or ``"test2"``.
        table: The paper's table number.
        goal: ``(x, y)`` of the goal [m].
        obstacle_centers: ``(x, y)`` of each obstacle centre [m], in the table's order.
    """

    name: str
    table: int
    goal: tuple[float, float]
    obstacle_centers: tuple[tuple[float, float], ...]


#: Table 1 (Test 1).
TEST1 = PaperScene(
    name="test1",
    table=1,
    goal=(0.35, 0.2),
    obstacle_centers=(
        (0.17, 0.3),
        (0.2, 0.7),
        (0.15, 0.9),
        (0.37, 0.5),
        (0.6, 0.5),
        (0.5, 1.2),
        (0.35, 1.0),
        (0.3, 1.37),
        (0.3, 1.2),
        (-0.15, 1.1),
    ),
)

#: Table 3 (Test 2).
TEST2 = PaperScene(
    name="test2",
    table=3,
    goal=(0.4, 1.1),
    obstacle_centers=(
        (0.2, 0.3),
        (0.2, 0.7),
        (0.15, 0.9),
        (0.37, 0.5),
        (0.6, 0.5),
        (0.5, 1.5),
        (0.35, 1.0),
        (-0.1, 1.3),
        (0.1, 1.5),
        (-0.15, 1.1),
    ),
)

PAPER_SCENES = {scene.name: scene for scene in (TEST1, TEST2)}


#: Why each value of :class:`PaperSetup` is what it is; the reproduction report prints this table.
PARAMETER_REASONS: dict[str, str] = {
    "n_links": "Given by the paper (15 DOF).",
    "link_length": "Given by the paper (0.2 m links).",
    "obstacle_radius": (
        "Not given; the paper draws circles. A quarter link; with rho0 the forbidden disc (0.06 m) stays inside "
        "the 0.10 m that separates the upright start of Test 2 from its nearest obstacles (8 and 9)."
    ),
    "rho0": "Not given. A 1 cm forbidden margin around each circle.",
    "rho1": (
        "Not given. The surface-to-surface gap between neighbouring obstacles of both tables (centres about 0.2 m "
        "apart), so that a link anywhere in a gap feels both neighbours: the field has no flat holes between obstacles."
    ),
    "attraction_gain": (
        "Not given. Only its ratio to the repulsion gain shapes the field; the damping is expressed in its units."
    ),
    "repulsion_gain": (
        "Not given. The paper reaches Test 2's goal within 0.02 m, so the goal must be near an equilibrium. It lies "
        "0.062 m from obstacle 7's surface, inside that obstacle's influence, where the barrier pushes with about "
        "370 k_rep; with 1e-5 that shifts the attraction's equilibrium by under 4 mm, a fifth of the tolerance."
    ),
}


@dataclass(frozen=True)
class PaperSetup:
    """The arm, obstacle size and potential parameters used for both tests.

    :data:`PARAMETER_REASONS` gives the reason for every value the paper does not state.

    Attributes:
        n_links: Links and joints.
        link_length: Length of every link [m].
        obstacle_radius: Radius of every circular obstacle [m].
        rho0: Forbidden margin :math:`\\rho_0` around each obstacle [m].
        rho1: Influence distance :math:`\\rho_1` [m].
        attraction_gain: :math:`k_{att}` [potential units / m^2].
        repulsion_gain: :math:`k_{rep}` [potential units x m].
    """

    n_links: int = 15
    link_length: float = 0.2
    obstacle_radius: float = 0.05
    rho0: float = 0.01
    rho1: float = 0.1
    attraction_gain: float = 1.0
    repulsion_gain: float = 1e-5

    @property
    def potential_params(self) -> PotentialParams:
        """The potential terms: attraction and obstacle repulsion only, as in the paper."""
        return PotentialParams(
            attraction=AttractionParams(self.attraction_gain),
            obstacles=RepulsionParams(self.repulsion_gain, self.rho0, self.rho1),
        )

    def make_chain(self) -> SerialChain:
        """The paper's planar arm; :math:`q = 0` is upright and fully stretched."""
        return planar_arm(self.n_links, self.link_length)

    def make_obstacles(self, scene: PaperScene) -> tuple[Sphere, ...]:
        """The scene's circles as spheres centred in the :math:`z = 0` plane."""
        return tuple(Sphere(np.array([x, y, 0.0]), self.obstacle_radius) for x, y in scene.obstacle_centers)

    def make_field(self, scene: PaperScene) -> PotentialField:
        """The total potential of ``scene``."""
        goal = np.array([*scene.goal, 0.0])
        return PotentialField(self.make_chain(), goal, self.make_obstacles(scene), self.potential_params)

    def start_configuration(self) -> NDArray[np.float64]:
        """The paper's start: upright and fully stretched, :math:`q = 0`."""
        return np.zeros(self.n_links)


PAPER_SETUP = PaperSetup()
