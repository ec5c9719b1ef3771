r"""The dense reward's shaping made potential-based at the learner's discount, for training only.

With :math:`\Phi = -(d / L + w_c s)` (:mod:`gym_newtonpf.reward` defines :math:`d`, :math:`L`,
:math:`w_c` and the shortfall :math:`s`), the env's progress and clearance terms are Ng, Harada and
Russell's (1999) shaping :math:`\gamma \Phi_t - \Phi_{t-1}` minus :math:`(1 - \gamma)(d_t / L + w_c s_t)`,
a cost on every step for the distance still to go and the margin still entered. :class:`DiscountedShaping`
adds that back:

.. math::

    r'_t = r_t + (1 - \gamma)\,\Big(\frac{d_t}{L} + w_c s_t\Big)
         = \gamma \Phi_t - \Phi_{t-1} + B\,[\text{success}_t] - P\,[\text{collision}_t],

so that a learner with discount :math:`\gamma` is no longer paid to close the distance now rather than by
a detour. Over an episode the shaping sums, discounted, to :math:`\gamma^T \Phi_T - \Phi_0`. Their theorem
(the optimal policy is the one of the bonus and the penalty alone) needs :math:`\Phi = 0` where an episode
ends, and here it holds only nearly: a success ends with
:math:`\Phi_T = -(d_T / L + w_c s_T)`, no more than :math:`\text{tolerance} / L + w_c` (0.107 with the
defaults) in size, against the bonus of 1; a collision, which the safety filter prevents, ends with
:math:`-(d_T / L + w_c)`.

It is a training reward, not the env's: its undiscounted returns grow with the time an episode spends far
from the goal, so the order of returns that :mod:`gym_newtonpf.reward` promises does not hold for it. An
evaluation through it reports success, collisions and clearance as the env's do, but its mean return is
not comparable with the env's. Dense rewards only; a sparse env passes through unchanged.

:math:`d_t` comes from the observation's ``achieved_goal`` and ``desired_goal`` (float32, as the learner
sees them) and :math:`s_t` from ``info["min_clearance"]``.

A config gives it its discount as a keyword argument, after the action wrapper it shapes, in
rl-baselines3-zoo's list form (the first wraps the env itself)::

    env_wrapper:
      - gym_newtonpf.end_effector_action.EndEffectorShapeTowardGoal
      - gym_newtonpf.discounted_shaping.DiscountedShaping: {gamma: 0.99}

Give the learner the same discount, or the shaping is not potential-based at it: ``newtonpf train`` refuses a
config whose ``gamma`` (or the algorithm's default) differs from the wrapper's.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from controllers._validation import check_in_range
from gym_newtonpf.reach_env import unwrapped_reach_env
from gym_newtonpf.reward import RewardParams, point_distance, shortfall


def shaping_correction(observation: dict[str, Any], min_clearance: float, params: RewardParams, gamma: float) -> float:
    """:math:`(1 - \\gamma)(d_t / L + w_c s_t)`, the term that makes the dense shaping potential-based at ``gamma``.

    Args:
        observation: The step's observation, with ``(3,)`` ``achieved_goal`` and ``desired_goal`` [m].
        min_clearance: The step's ``info["min_clearance"]`` [m].
        params: The env's reward weights.
        gamma: The learner's discount, in ``(0, 1]``.

    Returns:
        The correction, dimensionless like the reward, ``>= 0``.
    """
    distance = point_distance(observation["achieved_goal"], observation["desired_goal"])
    short = float(shortfall(np.float64(min_clearance), params.safety_margin))
    return (1.0 - gamma) * (distance / params.distance_scale + params.clearance_weight * short)


class DiscountedShaping(gym.Wrapper[Any, Any, Any, Any]):
    """Add :func:`shaping_correction` to every dense reward (module docstring).

    Args:
        env: A :class:`~gym_newtonpf.reach_env.ReachEnv`, possibly wrapped.
        gamma: The learner's discount, in ``(0, 1]``.

    Raises:
        TypeError: If ``env`` is not one of ours.
        ValueError: If ``gamma`` is outside ``(0, 1]``.
    """

    def __init__(self, env: gym.Env[Any, Any], gamma: float) -> None:
        super().__init__(env)
        base = unwrapped_reach_env(env, type(self).__name__)
        check_in_range("gamma", gamma, 0.0, 1.0, low_open=True)
        self.params: RewardParams = base.reward_params
        self.gamma = float(gamma)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        if self.params.reward_type == "dense":
            reward = float(reward) + shaping_correction(observation, info["min_clearance"], self.params, self.gamma)
        return observation, reward, terminated, truncated, info
