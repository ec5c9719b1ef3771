r"""Training starts on the way to the goal: a reverse curriculum without a schedule.

From the upright start an agent must fold a 3 m arm past the obstacles before the
goal pays anything but progress, and RL from scratch rarely gets there to learn
from it. Florensa et al. (*Reverse Curriculum Generation for Reinforcement
Learning*, CoRL 2017) start training episodes near the goal instead, where
reaching is likely, and move the starts back towards the real one.
:class:`ReverseStarts` does the simplest version of that for our scenes. At each
reset, with probability :math:`p` (``probability``), the episode starts at

.. math::
    q_0 = q_s + \alpha\, (q^* - q_s), \qquad \alpha \sim U(0, 1),

on the straight joint-space line from the scene's start :math:`q_s` (upright) to
a collision-free configuration :math:`q^*` that puts the end effector within 1 cm
of the goal, found by the same multi-start damped least squares as the scene
sampler's check (:func:`~gym_newtonpf.scene_sampler.goal_configuration`), from the
wrapper's own draws. A start that lies in a forbidden zone or outside the joint
limits, or a scene where no :math:`q^*` is found, falls back to the scene's own
start, without a second draw: on ``easy`` about three resets in four that try
find a clear start (114 of 150 with :math:`p = 1`), so :math:`p = 0.5` starts
some 38 % of the episodes on the way. The rest of the episode is the env's: the
same scene, goal, rewards and end.

It is inverse kinematics of the goal, not an expert: no action of any controller
enters it, only where an episode begins. So it is for training only; evaluate on
the env's own starts (``newtonpf train --reverse-starts P`` applies it to the
training envs and never to the validation ones). ``info["start_fraction"]`` is
:math:`\alpha` (0 where the episode starts at the scene's start). The draws come
from the wrapper's own generator, seeded by ``reset(seed=...)``, so a seed gives the
same starts every time and the env's scene sequence is the same as without it.
"""

from __future__ import annotations

from numbers import Real
from typing import Any

import gymnasium as gym
import numpy as np

from gym_newtonpf.reach_env import unwrapped_reach_env
from gym_newtonpf.scene_sampler import goal_configuration

#: Mixed into the reset seed, so that the starts' draws are not the env's own scene draws.
_SEED_SALT = 0x5EED_57A7


class ReverseStarts(gym.Wrapper[dict[str, Any], Any, dict[str, Any], Any]):
    """Start a share of the episodes between the scene's start and a configuration at the goal (module docstring).

    Args:
        env: A :class:`~gym_newtonpf.reach_env.ReachEnv`, possibly wrapped.
        probability: :math:`p`, the share of resets that try a start on the way, in [0, 1].

    Raises:
        TypeError: If ``env`` is not one of ours.
        ValueError: If ``probability`` is not a number in [0, 1].
    """

    def __init__(self, env: gym.Env[Any, Any], probability: float = 0.5) -> None:
        super().__init__(env)
        self._reach_env = unwrapped_reach_env(env, type(self).__name__)
        if isinstance(probability, bool) or not isinstance(probability, Real) or not 0.0 <= probability <= 1.0:
            raise ValueError(f"probability must be a number in [0, 1], got {probability!r}")
        self.probability: float = float(probability)
        self._rng: np.random.Generator | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
        observation, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self._rng = np.random.default_rng([seed, _SEED_SALT])
        elif self._rng is None:
            self._rng = np.random.default_rng()  # never seeded: as unseeded as the env itself
        info["start_fraction"] = 0.0
        if options or self._rng.random() >= self.probability:
            return observation, info  # a caller's own scene or start is left as it is
        base = self._reach_env
        scene = base.scene
        assert scene is not None
        at_goal = goal_configuration(self._rng, base.chain, scene, base.potential_params)
        if at_goal is None:
            return observation, info
        fraction = float(self._rng.uniform())
        start = scene.start + fraction * (at_goal - scene.start)
        if base.start_problem(start) is not None:
            return observation, info
        observation, info = self.env.reset(options={"scene": scene, "start": start})
        info["start_fraction"] = fraction
        return observation, info
