r"""Damped-least-squares inverse kinematics of the end-effector position.

.. math::
    \Delta q = -\alpha\, J^\top (J J^\top + \bar\lambda I)^{-1} (x_{ef} - x_g)

This is the Newton step of :mod:`controllers.newton` without obstacles: there
:math:`H = k_{att} J^\top J` is singular, so :math:`\lambda = k_{att}\bar\lambda_{max}`,
and :math:`(J^\top J + \bar\lambda I)^{-1} J^\top = J^\top (J J^\top + \bar\lambda I)^{-1}`.
The :math:`3 \times 3` form needs no :math:`n \times n` eigendecomposition, and the
whole iteration runs in one compiled call, so that checking whether a goal is
reachable from many starts (:mod:`gym_newtonpf.scene_sampler`) costs little.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers._jit import jit
from controllers._validation import as_finite_array, check_positive, check_positive_int
from controllers.chain import SerialChain
from controllers.kinematics import accumulate_point_jacobian, chain_arrays, compute_chain_pose


class IKResult(NamedTuple):
    """Outcome of :func:`solve_ik`.

    Attributes:
        q: ``(n,)`` final configuration [rad].
        iterations: Updates applied.
        reached: The end effector got within the tolerance.
        error: Final end-effector distance to the goal [m].
    """

    q: NDArray[np.float64]
    iterations: int
    reached: bool
    error: float


@jit
def solve_ik_kernel(  # type: ignore[no-untyped-def]
    q0, base_position, base_rotation, joint_positions, joint_rotations, joint_axes, link_segments, ee_point,
    goal, damping, step_size, tolerance, max_iterations,
):  # fmt: skip
    """Compiled loop of :func:`solve_ik`; returns ``(q, iterations, error)``."""
    n = q0.shape[0]
    q = q0.copy()
    jacobian = np.empty((3, n))
    error = np.inf
    for iteration in range(max_iterations + 1):
        origins, axes, _, _, ee = compute_chain_pose(
            q, base_position, base_rotation, joint_positions, joint_rotations, joint_axes, link_segments, ee_point
        )
        residual = ee - goal
        error = np.sqrt((residual * residual).sum())
        if error <= tolerance or iteration == max_iterations:
            return q, iteration, error
        accumulate_point_jacobian(origins, axes, n - 1, (ee[0], ee[1], ee[2]), jacobian)
        system = jacobian @ jacobian.T + damping * np.eye(3)
        q -= step_size * (jacobian.T @ np.linalg.solve(system, residual))
    return q, max_iterations, error


def solve_ik(
    chain: SerialChain,
    goal: ArrayLike,
    q0: ArrayLike,
    *,
    damping: float = 0.01,
    step_size: float = 0.5,
    tolerance: float = 1e-3,
    max_iterations: int = 200,
) -> IKResult:
    """Move the end effector to ``goal`` by damped least squares, ignoring obstacles.

    Args:
        chain: The arm.
        goal: ``(3,)`` target position [m].
        q0: ``(n,)`` start configuration [rad].
        damping: :math:`\\bar\\lambda` [m^2], > 0.
        step_size: :math:`\\alpha \\in (0, 1]`.
        tolerance: Stop within this distance of the goal [m].
        max_iterations: Budget of updates.

    Raises:
        ValueError: On bad input.
    """
    q0 = chain.check_configuration(q0, "q0")
    goal = as_finite_array("goal", goal, (3,))
    if not 0.0 < step_size <= 1.0:
        raise ValueError(f"step_size must lie in (0, 1], got {step_size}")
    q, iterations, error = solve_ik_kernel(
        np.array(q0),
        *chain_arrays(chain),
        goal,
        check_positive("damping", damping),
        float(step_size),
        check_positive("tolerance", tolerance),
        check_positive_int("max_iterations", max_iterations),
    )
    return IKResult(q, int(iterations), bool(error <= tolerance), float(error))
