r"""The ``observation`` key in the env's own units, so that a network sees every entry at order 1.

The raw vector mixes scales: joint angles of order 1 rad, joint steps of at most
``max_joint_step`` (0.02 rad), positions of order the reach :math:`L` (3 m), clearances
and obstacle vectors of at most ``sensing_range`` (0.5 m). An MLP trained from scratch
barely sees the joint steps. :class:`ScaledObservation` divides each block by its
physical scale, fixed by the env's parameters rather than fitted (so an agent needs
nothing beside its zip and the wrapper's name, which its agent card records):

| block of ``observation`` | divided by |
|---|---|
| joint angles :math:`q` | :math:`\pi` |
| last joint step | ``max_joint_step`` |
| end-effector position | :math:`L` |
| per-link clearance, per-link vector to the nearest obstacle | ``sensing_range`` |

``achieved_goal`` and ``desired_goal`` stay in metres, so that :meth:`compute_reward`
(HER) and ``is_success`` are untouched; other keys pass through. Use it as a run's
``env_wrapper: gym_newtonpf.scaled_observation.ScaledObservation``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from gym_newtonpf.reach_env import unwrapped_reach_env


class ScaledObservation(gym.ObservationWrapper[dict[str, Any], Any, dict[str, Any]]):
    """Divide each block of ``observation`` by its scale (module docstring).

    Args:
        env: A :class:`~gym_newtonpf.reach_env.ReachEnv`, possibly wrapped.

    Raises:
        TypeError: If ``env`` is not one of ours.
    """

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env)
        base = unwrapped_reach_env(env, type(self).__name__)
        n = base.chain.n_joints
        reach = float(base.chain.link_lengths.sum())
        self.scale: NDArray[np.float32] = np.concatenate(
            [
                np.full(n, np.pi),
                np.full(n, base.max_joint_step),
                np.full(3, reach),
                np.full(n, base.sensing_range),
                np.full(3 * n, base.sensing_range),
            ]
        ).astype(np.float32)
        raw = env.observation_space["observation"]  # type: ignore[index]
        keys = dict(env.observation_space.spaces)  # type: ignore[attr-defined]
        keys["observation"] = spaces.Box(raw.low / self.scale, raw.high / self.scale, raw.shape, np.float32)
        self.observation_space = spaces.Dict(keys)

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        return {**observation, "observation": (observation["observation"] / self.scale).astype(np.float32)}
