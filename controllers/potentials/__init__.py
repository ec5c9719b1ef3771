"""Potential fields: value, Cartesian gradient and Cartesian Hessian in closed form.

Each term of the paper's total potential (eq. 1) lives in its own module:

* :mod:`~controllers.potentials.attraction`: the quadratic pull of the end
  effector to the goal (eq. 5);
* :mod:`~controllers.potentials.repulsion`: Khatib's repulsion between a link
  and an obstacle (eq. 6);
* :mod:`~controllers.potentials.self_collision`: the same profile between two
  non-adjacent links;
* :mod:`~controllers.potentials.joint_limits`: the same profile on the distance
  of each joint angle to its limits.

The paper names the last two extensions without giving them; they reuse eq. 6
so that one set of parameters, :class:`RepulsionParams`, describes every
barrier.
"""

from controllers.potentials.attraction import AttractionParams, compute_attraction
from controllers.potentials.joint_limits import compute_joint_limit_repulsion
from controllers.potentials.params import PotentialDerivatives, PotentialParams, RepulsionParams
from controllers.potentials.repulsion import compute_khatib_profile, compute_obstacle_repulsion
from controllers.potentials.self_collision import compute_self_collision_repulsion

__all__ = [
    "AttractionParams",
    "PotentialDerivatives",
    "PotentialParams",
    "RepulsionParams",
    "compute_attraction",
    "compute_joint_limit_repulsion",
    "compute_khatib_profile",
    "compute_obstacle_repulsion",
    "compute_self_collision_repulsion",
]
