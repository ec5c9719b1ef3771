r"""Serial chains of revolute joints: the robot description.

A :class:`SerialChain` is the single source of truth for an arm's geometry. It
follows the URDF convention, so a URDF arm maps onto it joint by joint:

* Joint :math:`j` has a fixed placement :math:`({}^{j-1}R_j, {}^{j-1}p_j)` in the
  frame of the previous link (the base frame for :math:`j = 0`), then rotates by
  :math:`q_j` about its unit axis :math:`a_j`, given in its own frame:

  .. math::
      T_j = T_{j-1} \begin{bmatrix} {}^{j-1}R_j & {}^{j-1}p_j \\ 0 & 1 \end{bmatrix}
      \begin{bmatrix} \mathrm{Rot}(a_j, q_j) & 0 \\ 0 & 1 \end{bmatrix},
      \qquad T_{-1} = T_\text{base}.

* Link :math:`j` moves with frame :math:`T_j`. Its collision shape is a capsule:
  the segment between two points given in frame :math:`j`, swept by a sphere of
  ``link_radii[j]`` (radius 0 gives the paper's line links).
* The end effector is a point fixed in the last link's frame.

The planar arm of the paper is the special case where every axis is :math:`z`
and every link lies in the :math:`xy` plane; :func:`planar_arm` builds it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from controllers._validation import as_finite_array, check_non_negative, check_positive, check_positive_int, freeze


@dataclass(frozen=True, eq=False)
class SerialChain:
    r"""An open chain of ``n_joints`` revolute joints, one capsule link per joint.

    Attributes:
        joint_positions: ``(n, 3)`` placement :math:`{}^{j-1}p_j` of each joint in
            its parent link frame [m].
        joint_rotations: ``(n, 3, 3)`` fixed rotation :math:`{}^{j-1}R_j` of each
            joint frame relative to its parent.
        joint_axes: ``(n, 3)`` unit rotation axis of each joint, in the joint frame.
        link_segments: ``(n, 2, 3)`` endpoints of each link's capsule segment, in
            the link frame [m].
        link_radii: ``(n,)`` capsule radius of each link [m], >= 0.
        ee_point: ``(3,)`` end-effector point in the last link frame [m].
        joint_limits: ``(n, 2)`` lower and upper limit of each joint [rad];
            ``-inf``/``inf`` means unlimited.
        base_position: ``(3,)`` base frame origin in the world [m].
        base_rotation: ``(3, 3)`` base frame orientation in the world.
        link_names: One name per link, used to match simulator bodies.
    """

    joint_positions: NDArray[np.float64]
    joint_rotations: NDArray[np.float64]
    joint_axes: NDArray[np.float64]
    link_segments: NDArray[np.float64]
    link_radii: NDArray[np.float64]
    ee_point: NDArray[np.float64]
    joint_limits: NDArray[np.float64]
    base_position: NDArray[np.float64] = field(default_factory=lambda: freeze(np.zeros(3)))
    base_rotation: NDArray[np.float64] = field(default_factory=lambda: freeze(np.eye(3)))
    link_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = np.asarray(self.joint_positions).shape[0] if np.ndim(self.joint_positions) == 2 else -1
        if n < 1:
            raise ValueError(
                f"joint_positions must have shape (n_joints, 3) with n_joints >= 1, got shape {np.shape(self.joint_positions)}"
            )
        set_ = object.__setattr__
        set_(self, "joint_positions", as_finite_array("joint_positions", self.joint_positions, (n, 3)))
        rotations = as_finite_array("joint_rotations", self.joint_rotations, (n, 3, 3))
        for j, rotation in enumerate(rotations):
            if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-9) or np.linalg.det(rotation) < 0:
                raise ValueError(f"joint_rotations[{j}] must be a rotation matrix (orthonormal, det +1), got {rotation.tolist()}")
        set_(self, "joint_rotations", rotations)
        axes = np.array(as_finite_array("joint_axes", self.joint_axes, (n, 3)))
        norms = np.linalg.norm(axes, axis=1)
        if np.any(norms < 1e-12):
            j = int(np.argmin(norms))
            raise ValueError(f"joint_axes[{j}] must be a nonzero vector, got {axes[j].tolist()}")
        set_(self, "joint_axes", freeze(axes / norms[:, None]))
        set_(self, "link_segments", as_finite_array("link_segments", self.link_segments, (n, 2, 3)))
        radii = as_finite_array("link_radii", self.link_radii, (n,))
        if np.any(radii < 0):
            j = int(np.argmin(radii))
            raise ValueError(f"link_radii must be >= 0, got link_radii[{j}] = {radii[j]}")
        set_(self, "link_radii", radii)
        set_(self, "ee_point", as_finite_array("ee_point", self.ee_point, (3,)))
        limits = np.array(self.joint_limits, dtype=np.float64)
        if limits.shape != (n, 2):
            raise ValueError(f"joint_limits must have shape ({n}, 2), got shape {limits.shape}")
        if np.any(np.isnan(limits)) or np.any(limits[:, 0] >= limits[:, 1]):
            j = int(np.argmax(np.isnan(limits).any(axis=1) | (limits[:, 0] >= limits[:, 1])))
            raise ValueError(f"joint_limits[{j}] must satisfy lower < upper, got {limits[j].tolist()}")
        set_(self, "joint_limits", freeze(limits))
        set_(self, "base_position", as_finite_array("base_position", self.base_position, (3,)))
        base_rotation = as_finite_array("base_rotation", self.base_rotation, (3, 3))
        if not np.allclose(base_rotation @ base_rotation.T, np.eye(3), atol=1e-9) or np.linalg.det(base_rotation) < 0:
            raise ValueError(f"base_rotation must be a rotation matrix, got {base_rotation.tolist()}")
        set_(self, "base_rotation", base_rotation)
        names = tuple(self.link_names) if self.link_names else tuple(f"link{j}" for j in range(n))
        if len(names) != n:
            raise ValueError(f"link_names must have {n} entries, got {len(names)}")
        set_(self, "link_names", names)

    @property
    def n_joints(self) -> int:
        """Number of revolute joints, which is also the number of links."""
        return int(self.joint_positions.shape[0])

    @cached_property
    def sweep_radii(self) -> NDArray[np.float64]:
        r"""``(n, n)`` bounds :math:`R_{ji}` [m] on the distance from joint :math:`j` to any point of link :math:`i \ge j`.

        Valid for every configuration: the chain's offsets between joints :math:`j`
        and :math:`i` plus link :math:`i`'s extent, which bounds any folding in
        between. Entries with :math:`i < j` are zero (joint :math:`j` does not move link :math:`i`).
        :mod:`controllers.sweep` certifies motions with them; computed once per chain.
        """
        offsets = np.linalg.norm(self.joint_positions, axis=1)  # |o_k - o_{k-1}|, whatever the angles
        extents = np.linalg.norm(self.link_segments, axis=2).max(axis=1) + self.link_radii
        n = self.n_joints
        radii = np.zeros((n, n))
        for j in range(n):
            for i in range(j, n):
                radii[j, i] = offsets[j + 1 : i + 1].sum() + extents[i]
        return freeze(radii)

    @cached_property
    def sweep_joint_reach(self) -> NDArray[np.float64]:
        r"""``(n,)`` :math:`\max_i R_{ji}` [m per rad]: how far any point of the arm can move per radian of joint :math:`j`
        alone (:attr:`sweep_radii`); computed once per chain, as :func:`controllers.sweep.find_sweep_entry` asks for it at
        every step of a plan.
        """
        return freeze(self.sweep_radii.max(axis=1))

    @cached_property
    def sweep_reach(self) -> float:
        r"""The largest :math:`\sum_{j \le i} R_{ji}` over links :math:`i` [m per rad]: how far a point of the arm can
        move at most when every joint turns by 1 rad (:attr:`sweep_radii`); computed once per chain, as the damper asks
        for it at every step (:func:`controllers.damper.certify_margin`).
        """
        return float(self.sweep_radii.sum(axis=0).max())

    @property
    def link_lengths(self) -> NDArray[np.float64]:
        """``(n,)`` length of each link's capsule segment [m]."""
        return np.linalg.norm(self.link_segments[:, 1] - self.link_segments[:, 0], axis=1)

    @property
    def is_planar(self) -> bool:
        """True when every joint turns about world z and every link lies in z = const."""
        if not np.allclose(self.base_rotation[:, 2], [0.0, 0.0, 1.0]):
            return False
        axes_z = np.allclose(self.joint_axes, [0.0, 0.0, 1.0])
        rotations_about_z = np.allclose(self.joint_rotations[:, :, 2], [0.0, 0.0, 1.0])
        flat = np.allclose(self.joint_positions[:, 2], 0.0) and np.allclose(self.link_segments[:, :, 2], 0.0)
        return bool(axes_z and rotations_about_z and flat and np.isclose(self.ee_point[2], 0.0))

    def stop_at_limits(self, q: NDArray[np.float64], step: NDArray[np.float64]) -> NDArray[np.float64]:
        """The ``(n,)`` step [rad] from ``q`` with each joint that would pass its limit stopped on it.

        A joint cannot pass its limit (a simulator's or a robot's joint stops there), so a
        step that judges or predicts the arm's motion must leave that share out. ``step``
        itself is returned, bit for bit, when no joint would pass.
        """
        target = q + step
        low, high = self.joint_limits.T
        if (target < low).any() or (target > high).any():
            return np.clip(target, low, high) - q
        return step

    def check_configuration(self, q: ArrayLike, name: str = "q") -> NDArray[np.float64]:
        """Return ``q`` as a read-only ``(n,)`` float array [rad], or raise ``ValueError``."""
        return as_finite_array(name, q, (self.n_joints,))


def planar_arm(
    n_links: int = 15,
    link_length: float = 0.2,
    link_radius: float = 0.0,
    joint_limit: float = np.pi,
) -> SerialChain:
    """The paper's planar hyper-redundant arm.

    Every joint turns about world :math:`z`; link :math:`j` runs from joint
    :math:`j` to joint :math:`j+1` along its frame's :math:`y` axis, so
    :math:`q = 0` is the upright, fully stretched start of the paper's tests. The
    base joint sits at the world origin and the end effector is the tip of the
    last link.

    Args:
        n_links: Number of links and joints (the paper uses 15).
        link_length: Length of every link [m] (the paper uses 0.2).
        link_radius: Capsule radius of every link [m]; 0 gives line links as in
            the paper.
        joint_limit: Symmetric limit :math:`|q_j| \\le` ``joint_limit`` [rad];
            ``inf`` for none. The default :math:`\\pi` is the widest range in
            which a planar joint angle is unique.

    Returns:
        The chain, with ``n_joints == n_links``.
    """
    n = check_positive_int("n_links", n_links)
    length = check_positive("link_length", link_length)
    radius = check_non_negative("link_radius", link_radius)
    if not (isinstance(joint_limit, (int, float)) and joint_limit > 0):
        raise ValueError(f"joint_limit must be > 0 (inf for none), got {joint_limit!r}")
    tip = np.array([0.0, length, 0.0])
    joint_positions = np.tile(tip, (n, 1))
    joint_positions[0] = 0.0
    return SerialChain(
        joint_positions=joint_positions,
        joint_rotations=np.tile(np.eye(3), (n, 1, 1)),
        joint_axes=np.tile([0.0, 0.0, 1.0], (n, 1)),
        link_segments=np.tile(np.stack([np.zeros(3), tip]), (n, 1, 1)),
        link_radii=np.full(n, radius),
        ee_point=tip,
        joint_limits=np.tile([-float(joint_limit), float(joint_limit)], (n, 1)),
    )
