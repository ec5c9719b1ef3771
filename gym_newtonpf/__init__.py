"""PyBullet-backed Gymnasium environments: redundant planar arms reaching among obstacles.

Importing the package registers the environments below with Gymnasium; every id
is listed in :data:`ENV_IDS`::

    import gymnasium as gym
    import gym_newtonpf

    env = gym.make("NewtonPF/PlanarReach-v1", render_mode="rgb_array")

One class, :class:`~gym_newtonpf.reach_env.ReachEnv`, serves every id; the
variants differ only in their registration kwargs.
"""

from __future__ import annotations

from gymnasium.envs.registration import register

from gym_newtonpf.reach_env import ReachEnv
from gym_newtonpf.scenes import Scene

#: Control ticks before ``TimeLimit`` truncates an episode (5 s at the default 60 Hz).
MAX_EPISODE_STEPS = 300

_VARIANTS: dict[str, dict[str, object]] = {
    "PlanarReach": {"scene": "random", "difficulty": "medium"},
    "PlanarReachEasy": {"scene": "random", "difficulty": "easy"},
    "PlanarReachHard": {"scene": "random", "difficulty": "hard"},
    "PlanarReachSparse": {"scene": "random", "difficulty": "medium", "reward_type": "sparse"},
    "PlanarReachTest1": {"scene": "test1"},
    "PlanarReachTest2": {"scene": "test2"},
}

ENV_IDS: list[str] = []
for _name, _kwargs in _VARIANTS.items():
    _id = f"NewtonPF/{_name}-v1"
    register(id=_id, entry_point="gym_newtonpf.reach_env:ReachEnv", kwargs=_kwargs, max_episode_steps=MAX_EPISODE_STEPS)
    ENV_IDS.append(_id)

__all__ = ["ENV_IDS", "MAX_EPISODE_STEPS", "ReachEnv", "Scene"]
