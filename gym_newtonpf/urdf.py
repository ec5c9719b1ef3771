"""Generate the arm's URDF from its :class:`~controllers.chain.SerialChain`.

The chain is the single source of truth for the geometry: every URDF joint takes
its placement, axis and limits from it (the limits widened by
:data:`PYBULLET_LIMIT_MARGIN`), and every link's collision capsule is
the chain's link segment and radius, so PyBullet and :mod:`controllers` describe
the same arm (the tests check that their link positions agree).

URDF conventions used: a joint's ``origin`` places it in its parent link frame,
with ``rpy`` the fixed-axis roll-pitch-yaw angles, :math:`R = R_z(y) R_y(p) R_x(r)`;
a capsule lies along the local :math:`z` axis of its geometry origin.
"""

from __future__ import annotations

import math
from xml.sax.saxutils import quoteattr

import numpy as np
from numpy.typing import NDArray

from controllers.chain import SerialChain
from controllers.shapes import rotation_from_z

#: Radius [m] drawn for links whose collision radius is zero (the paper's line links).
MIN_VISUAL_RADIUS = 0.008
#: Mass [kg] of every link; the arm is position-controlled and gravity is off, so it only shapes the motor dynamics.
LINK_MASS = 0.1
#: PyBullet cannot collide a capsule of radius 0; zero-radius links get this collision radius [m].
MIN_COLLISION_RADIUS = 1e-4
#: How far [rad] beyond the chain's limits the URDF puts PyBullet's joint limits. The env stops each joint at the
#: chain's limit itself (:meth:`~controllers.chain.SerialChain.stop_at_limits`, as the controllers predict), so
#: PyBullet's limit is a safety net that is never reached. On the limit itself PyBullet's joint-limit constraint
#: kicked the rest of the arm: a joint held on pi and nudged past it moved the others by up to 0.02 rad more than
#: commanded, and a link 66 mm from an obstacle ended the tick 2 mm inside its zone (medium scene 2,000,640, README).
PYBULLET_LIMIT_MARGIN = 0.05

ARM_COLOR = "0.15 0.35 0.75 1"
EE_COLOR = "0.95 0.6 0.1 1"
BASE_COLOR = "0.3 0.3 0.3 1"


def rotation_to_rpy(rotation: NDArray[np.float64]) -> tuple[float, float, float]:
    """Fixed-axis roll, pitch, yaw of a rotation matrix, :math:`R = R_z(y) R_y(p) R_x(r)`."""
    r = np.asarray(rotation, dtype=np.float64)
    pitch = math.asin(-max(-1.0, min(1.0, r[2, 0])))
    if abs(r[2, 0]) < 1.0 - 1e-12:
        roll = math.atan2(r[2, 1], r[2, 2])
        yaw = math.atan2(r[1, 0], r[0, 0])
    else:  # gimbal lock: only roll - yaw (or roll + yaw) is defined; put it all in yaw
        roll = 0.0
        yaw = math.atan2(-r[0, 1], r[1, 1])
    return roll, pitch, yaw


def _origin(xyz: NDArray[np.float64], rotation: NDArray[np.float64]) -> str:
    roll, pitch, yaw = rotation_to_rpy(rotation)
    return f'<origin xyz="{xyz[0]:.17g} {xyz[1]:.17g} {xyz[2]:.17g}" rpy="{roll:.17g} {pitch:.17g} {yaw:.17g}"/>'


def _capsule_link(name: str, start: NDArray[np.float64], end: NDArray[np.float64], radius: float) -> str:
    middle = 0.5 * (start + end)
    rotation = rotation_from_z(end - start)
    length = float(np.linalg.norm(end - start))
    collision_radius = max(radius, MIN_COLLISION_RADIUS)
    visual_radius = max(radius, MIN_VISUAL_RADIUS)
    # A solid rod about its centre: I = m L^2 / 12 across, m r^2 / 2 along (floored to stay positive).
    across = LINK_MASS * (length**2 / 12.0 + collision_radius**2 / 4.0) + 1e-8
    along = LINK_MASS * collision_radius**2 / 2.0 + 1e-8
    origin = _origin(middle, rotation)
    return f"""  <link name={quoteattr(name)}>
    <inertial>{origin}<mass value="{LINK_MASS}"/>
      <inertia ixx="{across:.9g}" iyy="{across:.9g}" izz="{along:.9g}" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual>{origin}<geometry><capsule radius="{visual_radius:.9g}" length="{length:.17g}"/></geometry>
      <material name="arm"><color rgba="{ARM_COLOR}"/></material></visual>
    <collision>{origin}<geometry><capsule radius="{collision_radius:.17g}" length="{length:.17g}"/></geometry></collision>
  </link>
"""


def chain_to_urdf(chain: SerialChain, name: str = "arm") -> str:
    """URDF text of ``chain``: a base link, one revolute joint and capsule link per chain joint, and an ``ee`` link.

    Each revolute joint's limits are the chain's widened by :data:`PYBULLET_LIMIT_MARGIN`.

    Joints are named ``joint0 ... joint{n-1}`` and links take ``chain.link_names``;
    the end effector is a fixed child ``ee`` of the last link, at ``chain.ee_point``.
    The base pose (``chain.base_position``/``base_rotation``) is applied when loading.
    """
    n = chain.n_joints
    parts = [f'<?xml version="1.0"?>\n<robot name={quoteattr(name)}>\n']
    parts.append(
        f"""  <link name="base">
    <inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><cylinder radius="0.04" length="0.02"/></geometry>
      <material name="base"><color rgba="{BASE_COLOR}"/></material></visual>
  </link>
"""
    )
    for j in range(n):
        parent = "base" if j == 0 else chain.link_names[j - 1]
        child = chain.link_names[j]
        low, high = chain.joint_limits[j]
        kind = "continuous" if not (np.isfinite(low) and np.isfinite(high)) else "revolute"
        low, high = low - PYBULLET_LIMIT_MARGIN, high + PYBULLET_LIMIT_MARGIN
        limit = f'<limit lower="{low:.17g}" upper="{high:.17g}" effort="1000" velocity="100"/>' if kind == "revolute" else ""
        axis = chain.joint_axes[j]
        parts.append(
            f"""  <joint name="joint{j}" type="{kind}">
    <parent link={quoteattr(parent)}/><child link={quoteattr(child)}/>
    {_origin(chain.joint_positions[j], chain.joint_rotations[j])}
    <axis xyz="{axis[0]:.17g} {axis[1]:.17g} {axis[2]:.17g}"/>{limit}
  </joint>
"""
        )
        parts.append(_capsule_link(child, chain.link_segments[j, 0], chain.link_segments[j, 1], float(chain.link_radii[j])))
    ee = chain.ee_point
    parts.append(
        f"""  <joint name="ee_joint" type="fixed">
    <parent link={quoteattr(chain.link_names[-1])}/><child link="ee"/>
    <origin xyz="{ee[0]:.17g} {ee[1]:.17g} {ee[2]:.17g}" rpy="0 0 0"/>
  </joint>
  <link name="ee">
    <inertial><mass value="0.001"/><inertia ixx="1e-8" iyy="1e-8" izz="1e-8" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><sphere radius="0.015"/></geometry><material name="ee"><color rgba="{EE_COLOR}"/></material></visual>
  </link>
</robot>
"""
    )
    return "".join(parts)
