r"""Forward kinematics and partial Jacobians of a :class:`~controllers.chain.SerialChain`.

For a point :math:`p` rigidly attached to link :math:`i`, the position Jacobian
(the paper's *partial Jacobian*) has one column per joint:

.. math::
    J_{:,j}(p) = \begin{cases} \hat a_j \times (p - o_j) & j \le i \\ 0 & j > i \end{cases}

where :math:`o_j` is the world position of joint :math:`j` and :math:`\hat a_j`
its world axis. Columns past the link are zero because later joints do not move
it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers._jit import jit, jit_inline
from controllers._validation import as_finite_array
from controllers.chain import SerialChain


class ChainPose(NamedTuple):
    """World-frame placement of every link of a chain at one configuration.

    Attributes:
        joint_origins: ``(n, 3)`` world position :math:`o_j` of each joint [m];
            link ``j``'s frame has the same origin.
        joint_axes: ``(n, 3)`` world unit axis :math:`\\hat a_j` of each joint.
        link_rotations: ``(n, 3, 3)`` world orientation of each link frame.
        link_segments: ``(n, 2, 3)`` world endpoints of each link's capsule segment [m].
        ee_position: ``(3,)`` world end-effector position [m].
    """

    joint_origins: NDArray[np.float64]
    joint_axes: NDArray[np.float64]
    link_rotations: NDArray[np.float64]
    link_segments: NDArray[np.float64]
    ee_position: NDArray[np.float64]


@jit_inline
def _matvec3(matrix, vector, out):  # type: ignore[no-untyped-def]
    for r in range(3):
        out[r] = matrix[r, 0] * vector[0] + matrix[r, 1] * vector[1] + matrix[r, 2] * vector[2]


@jit_inline
def _matmul3(left, right, out):  # type: ignore[no-untyped-def]
    for r in range(3):
        for c in range(3):
            out[r, c] = left[r, 0] * right[0, c] + left[r, 1] * right[1, c] + left[r, 2] * right[2, c]


@jit_inline
def _axis_angle_matrix(axis, angle, out):  # type: ignore[no-untyped-def]
    # Rodrigues: R = I cos + (1 - cos) a a^T + sin [a]x, for a unit axis.
    c = np.cos(angle)
    s = np.sin(angle)
    t = 1.0 - c
    x, y, z = axis[0], axis[1], axis[2]
    out[0, 0] = c + t * x * x
    out[0, 1] = t * x * y - s * z
    out[0, 2] = t * x * z + s * y
    out[1, 0] = t * x * y + s * z
    out[1, 1] = c + t * y * y
    out[1, 2] = t * y * z - s * x
    out[2, 0] = t * x * z - s * y
    out[2, 1] = t * y * z + s * x
    out[2, 2] = c + t * z * z


@jit
def compute_chain_pose(  # type: ignore[no-untyped-def]
    q, base_position, base_rotation, joint_positions, joint_rotations, joint_axes, link_segments, ee_point
):
    """Compiled forward kinematics on raw arrays; see :func:`forward_kinematics`."""
    n = q.shape[0]
    origins = np.empty((n, 3))
    axes = np.empty((n, 3))
    rotations = np.empty((n, 3, 3))
    segments = np.empty((n, 2, 3))
    ee = np.empty(3)
    rotation = base_rotation.copy()
    position = base_position.copy()
    offset = np.empty(3)
    fixed = np.empty((3, 3))
    turn = np.empty((3, 3))
    for j in range(n):
        _matvec3(rotation, joint_positions[j], offset)
        for r in range(3):
            position[r] += offset[r]
        _matmul3(rotation, joint_rotations[j], fixed)
        _matvec3(fixed, joint_axes[j], axes[j])
        _axis_angle_matrix(joint_axes[j], q[j], turn)
        _matmul3(fixed, turn, rotation)
        origins[j] = position
        rotations[j] = rotation
        for e in range(2):
            _matvec3(rotation, link_segments[j, e], offset)
            for r in range(3):
                segments[j, e, r] = position[r] + offset[r]
    _matvec3(rotation, ee_point, offset)
    for r in range(3):
        ee[r] = position[r] + offset[r]
    return origins, axes, rotations, segments, ee


@jit_inline
def accumulate_point_jacobian(origins, axes, link, point, out):  # type: ignore[no-untyped-def]
    """Write the ``(3, n)`` Jacobian of a world ``point`` fixed to ``link`` into ``out``."""
    n = origins.shape[0]
    for j in range(n):
        if j > link:
            out[0, j] = 0.0
            out[1, j] = 0.0
            out[2, j] = 0.0
            continue
        dx = point[0] - origins[j, 0]
        dy = point[1] - origins[j, 1]
        dz = point[2] - origins[j, 2]
        out[0, j] = axes[j, 1] * dz - axes[j, 2] * dy
        out[1, j] = axes[j, 2] * dx - axes[j, 0] * dz
        out[2, j] = axes[j, 0] * dy - axes[j, 1] * dx


_Array = NDArray[np.float64]


def chain_arrays(chain: SerialChain) -> tuple[_Array, _Array, _Array, _Array, _Array, _Array, _Array]:
    """The chain's arrays in the argument order of :func:`compute_chain_pose` (after ``q``)."""
    return (
        chain.base_position,
        chain.base_rotation,
        chain.joint_positions,
        chain.joint_rotations,
        chain.joint_axes,
        chain.link_segments,
        chain.ee_point,
    )


def forward_kinematics(chain: SerialChain, q: ArrayLike) -> ChainPose:
    """World placement of every link at configuration ``q``.

    Args:
        chain: The arm.
        q: ``(n,)`` joint angles [rad].

    Returns:
        The :class:`ChainPose`.

    Raises:
        ValueError: If ``q`` has the wrong shape or is not finite.
    """
    q = chain.check_configuration(q)
    return ChainPose(*compute_chain_pose(q, *chain_arrays(chain)))


def compute_point_jacobian(pose: ChainPose, link: int, point: ArrayLike) -> NDArray[np.float64]:
    """Partial Jacobian of a world point rigidly attached to ``link``.

    Args:
        pose: Output of :func:`forward_kinematics`.
        link: Index of the link the point is attached to, in ``[0, n)``.
        point: ``(3,)`` world position of the point [m].

    Returns:
        ``(3, n)`` Jacobian :math:`\\partial p / \\partial q` [m/rad].
    """
    n = pose.joint_origins.shape[0]
    if isinstance(link, bool) or not isinstance(link, (int, np.integer)) or not 0 <= link < n:
        raise ValueError(f"link must be an integer in [0, {n}), got {link!r}")
    point = as_finite_array("point", point, (3,))
    jacobian = np.empty((3, n))
    accumulate_point_jacobian(pose.joint_origins, pose.joint_axes, int(link), point, jacobian)
    return jacobian


def compute_ee_jacobian(chain: SerialChain, pose: ChainPose) -> NDArray[np.float64]:
    """``(3, n)`` Jacobian of the end-effector position [m/rad]."""
    return compute_point_jacobian(pose, chain.n_joints - 1, pose.ee_position)
