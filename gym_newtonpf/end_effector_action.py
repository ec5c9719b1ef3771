r"""End-effector actions: the agent moves the tip, damped least squares moves the joints.

Joint-space RL on a 15-joint arm explores 15 dimensions to steer a point in a
plane. panda-gym's default (``control_type="ee"``) gives the agent the
end-effector displacement instead and resolves it to joints with the arm's
kinematics; :class:`EndEffectorAction` does the same for our arms. The action
:math:`a \in [-1, 1]^2` asks for the planar tip displacement
:math:`\Delta x = \delta\, a` [m] (:math:`\delta` = ``max_step``), and the joints take the damped
least-squares step (Wampler's, Nakamura and Hanafusa's)

.. math::
    \Delta q = J^\top (J J^\top + \lambda^2 I)^{-1}\, \Delta x, \qquad
    a_{env} = \frac{s\, \Delta q}{\Delta q_{max}}, \quad
    s = \min\Big(1, \frac{\Delta q_{max}}{\lVert \Delta q \rVert_\infty}\Big),

with :math:`J` the ``(2, n)`` planar rows of the end-effector Jacobian at the
measured angles, :math:`\lambda` = ``damping`` [m] (which keeps the step finite
where the arm is stretched and :math:`J` loses rank), and the joint step scaled
down as a whole (keeping its direction) to the env's per-tick bound.

This is a change of action coordinates, not an expert: no potential field, no
obstacle and (unless ``toward_goal``, below) no goal enters it, and the minimum-norm joint step does nothing to
keep the links off the obstacles. So the agent alone must route the tip so that
the arm behind it stays clear; with the safety filter between this wrapper and
the env (``newtonpf train --safety-filter`` puts it there) the filter
judges the resolved joint steps and holds the links off. An agent trained through it counts as trained
without expert data.

**Shape modes.** The minimum-norm step leaves the arm's shape to the path of
the tip, and that shape is what hits the obstacles (a tip that heads straight
for the goal collides in most ``easy`` scenes). With ``shape_modes=k > 0`` the
action gains :math:`k` entries :math:`b \in [-1, 1]^k` that bend the arm in
the null space of the tip, after Chirikjian and Burdick's modal approach to
hyper-redundant arms: the low-frequency joint patterns
:math:`\Phi_{im} = \cos(\pi m (i + \tfrac12) / n)`, :math:`m = 0 \dots k-1`
(:math:`m = 0` curls every joint alike, :math:`m = 1` bends the two halves
opposite ways, and so on), are projected so that they leave the tip nearly where
it is to first order (exactly as :math:`\lambda \to 0`; with damping the tip drifts
where a singular value of :math:`J` is near :math:`\lambda`):

.. math::
    \Delta q = J^+_\lambda\, \delta a + (I - J^+_\lambda J)\, \Delta q_{max} \Phi b,
    \qquad J^+_\lambda = J^\top (J J^\top + \lambda^2 I)^{-1},

then bounded per joint as above, the bend and the tip step together (so a large
bend shortens the tip step). Still kinematics only: nothing in it knows
where an obstacle is. :class:`EndEffectorShapeAction` is the same wrapper with
:data:`DEFAULT_SHAPE_MODES` modes, named so that a config can give it by its class alone
(``env_wrapper: {gym_newtonpf.end_effector_action.EndEffectorAction: {shape_modes: 4}}`` is the same).

**Toward the goal.** With ``toward_goal=True`` the agent's tip displacement is a
correction to a script that heads straight for the goal: the requested displacement is

.. math::
    \Delta x = \min\Big(1, \frac{\delta}{\lVert x_g - x_{ef} \rVert}\Big)(x_g - x_{ef}) + \delta a,

so that the zero action walks the tip to the goal in a straight line at up to
:math:`\delta` per tick, and the agent learns only where to leave that line and how to
bend the arm (residual RL on a hand-written controller, as Johannink et al. 2019 do on
a proportional one). The script knows the goal, as the observation does, and nothing of
the obstacles: it is not the Newton expert, and no expert data enter the training.
Behind the safety filter, with the zero action, it reaches 5 of the first 40 ``easy``
validation scenes (12.5 %) and collides in none.
:class:`EndEffectorShapeTowardGoal` is the 4-mode wrapper with it, for configs.

The observation is the env's, unchanged.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from controllers._validation import check_positive
from controllers.kinematics import compute_ee_jacobian, forward_kinematics
from gym_newtonpf.reach_env import unwrapped_reach_env

#: Default :math:`\delta` [m]: 2 cm per tick (1.2 m/s at 60 Hz), the goal's tolerance, so a full step can overshoot
#: it but a proportional one settles in it; an episode of 300 ticks can travel 6 m, twice the arm's reach.
DEFAULT_MAX_STEP = 0.02
#: Default :math:`\lambda` [m]: the step stays finite at the stretched start, where :math:`J` has rank 1.
DEFAULT_DAMPING = 0.05
#: Shape modes of :class:`EndEffectorShapeAction`: a curl, an S, and two finer bends.
DEFAULT_SHAPE_MODES = 4


class EndEffectorAction(gym.ActionWrapper[Any, NDArray[np.float32], NDArray[np.float32]]):
    """The agent's action is a planar tip displacement, resolved to joint steps (module docstring).

    Args:
        env: A :class:`~gym_newtonpf.ReachEnv` with a planar arm, wrapped or not.
        max_step: :math:`\\delta > 0` [m], the tip displacement of a unit action (before the per-joint bound).
        damping: :math:`\\lambda > 0` [m], the damped least-squares damping.
        shape_modes: :math:`k`, the null-space bending modes the action also holds, from 0 (the tip only)
            to the arm's joint count.
        toward_goal: Add the action's tip displacement to a straight step towards the goal (module docstring).

    Raises:
        TypeError: If ``env`` is not one of ours.
        ValueError: If ``env``'s arm is not planar, ``max_step`` or ``damping`` is not positive, ``shape_modes``
            is not an integer in ``[0, n]``, or ``toward_goal`` is not a bool.
    """

    def __init__(
        self,
        env: gym.Env[Any, Any],
        max_step: float = DEFAULT_MAX_STEP,
        damping: float = DEFAULT_DAMPING,
        shape_modes: int = 0,
        toward_goal: bool = False,
    ) -> None:
        super().__init__(env)
        base = unwrapped_reach_env(env, type(self).__name__)
        self._reach_env = base
        if not base.chain.is_planar:
            raise ValueError(f"{type(self).__name__} needs a planar arm (every joint about z)")
        self.max_step = check_positive("max_step", max_step)
        self.damping = check_positive("damping", damping)
        n = base.chain.n_joints
        if isinstance(shape_modes, bool) or not isinstance(shape_modes, (int, np.integer)) or not 0 <= shape_modes <= n:
            raise ValueError(f"shape_modes must be an integer in [0, {n}] (the arm's joints), got {shape_modes!r}")
        self.shape_modes = int(shape_modes)
        if not isinstance(toward_goal, (bool, np.bool_)):
            raise ValueError(f"toward_goal must be True or False, got {toward_goal!r}")
        self.toward_goal = bool(toward_goal)
        #: ``(n, k)`` mode shapes :math:`\Phi`, one column per mode, entries in [-1, 1] (mode 0 all ones).
        self.modes = np.cos(np.pi * np.outer(np.arange(n) + 0.5, np.arange(shape_modes)) / n)
        self.action_space = spaces.Box(-1.0, 1.0, (2 + shape_modes,), np.float32)

    def action(self, action: NDArray[np.float32]) -> NDArray[np.float32]:
        """The env's joint action in [-1, 1]^n for ``action``: ``(2 + k,)`` in [-1, 1], the tip's, then the modes'."""
        command = np.asarray(action, dtype=np.float64)
        size = 2 + self.shape_modes
        if command.shape != (size,) or not np.all(np.isfinite(command)) or np.abs(command).max() > 1.0:
            raise ValueError(f"action must be a finite ({size},) array in [-1, 1], got {action!r}")
        base = self._reach_env
        pose = forward_kinematics(base.chain, base.joint_angles)
        jacobian = compute_ee_jacobian(base.chain, pose)[:2]
        # J^+ = J^T (J J^T + lambda^2 I)^-1, as (n, 2).
        pseudo_inverse = np.linalg.solve(jacobian @ jacobian.T + self.damping**2 * np.eye(2), jacobian).T
        displacement = self.max_step * command[:2]
        if self.toward_goal:
            assert base.scene is not None
            to_goal = base.scene.goal[:2] - pose.ee_position[:2]
            distance = float(np.hypot(to_goal[0], to_goal[1]))
            displacement = displacement + (to_goal if distance <= self.max_step else to_goal * (self.max_step / distance))
        step = pseudo_inverse @ displacement
        if self.shape_modes:
            bend = base.max_joint_step * (self.modes @ command[2:])
            step += bend - pseudo_inverse @ (jacobian @ bend)
        largest = np.abs(step).max()
        if largest > base.max_joint_step:
            step *= base.max_joint_step / largest
        return np.clip(step / base.max_joint_step, -1.0, 1.0).astype(np.float32)


class EndEffectorShapeAction(EndEffectorAction):
    """:class:`EndEffectorAction` with :data:`DEFAULT_SHAPE_MODES` null-space bending modes: a ``(6,)`` action."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env, shape_modes=DEFAULT_SHAPE_MODES)


class EndEffectorShapeTowardGoal(EndEffectorAction):
    """:class:`EndEffectorShapeAction` as a correction to a straight step towards the goal: a ``(6,)`` action."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env, shape_modes=DEFAULT_SHAPE_MODES, toward_goal=True)
