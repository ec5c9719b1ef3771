r"""Residual policy learning on the Newton expert: the agent learns a correction to the reactive controller.

Residual policy learning (Silver, Allen, Tenenbaum and Kaelbling, 2018) acts with
a fixed controller's action plus a learned one. :class:`ResidualAction` makes
that an environment, so that any SB3 algorithm trains the correction
:math:`r \in [-1, 1]^n`: the env takes

.. math::
    a = D\big(\mathrm{clip}(a_N + \kappa\, r,\ -1,\ 1)\big),

where :math:`a_N` is the reactive Newton expert's action at the measured state
(:func:`~gym_newtonpf.expert.reactive_labels`, the margin gains by default),
:math:`\kappa` is ``scale`` and :math:`D` is the expert's velocity damper
(:class:`~gym_newtonpf.safety_filter.SafetyFilter`'s, at the configuration the
expert saw), which scales the sum
down until no tick closes more than half of any gap, as the expert's own action
always is. With :math:`r = 0` the env behaves exactly as the reactive expert,
so training starts from the expert's success rather than from a random arm.

The observation gains the key ``"base_action"``, :math:`a_N` (``(n,)``, in
[-1, 1]): the correction sees what it corrects. ``info["policy_time_us"]`` is
the time the wrapper spent on the expert and the damper at that step, which
``newtonpf eval`` adds to the agent's own decision time.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from controllers._validation import check_in_range
from gym_newtonpf.expert import DAMPER_FRACTION, DEFAULT_GAINS, reactive_labels
from gym_newtonpf.reach_env import ReachEnv
from gym_newtonpf.safety_filter import damper_scale

#: A damper scale above ``1 - DAMPER_ROUNDING`` counts as 1: the float32 rounding of an action (about 6e-8), not a cut.
DAMPER_ROUNDING = 1e-6
#: Default :math:`\kappa`: the correction can at most half-reverse a saturated expert action.
DEFAULT_RESIDUAL_SCALE = 0.5


class ResidualAction(gym.Wrapper[dict[str, NDArray[np.float32]], NDArray[np.float32], Any, NDArray[np.float32]]):
    """The agent's action is a correction to the reactive Newton expert's (module docstring).

    Args:
        env: One of our envs, wrapped or not.
        scale: :math:`\\kappa \\in (0, 2]`, the correction's weight.
        gains: The expert's gains (``"margin"`` or ``"paper"``).

    Raises:
        ValueError: If ``env`` is not a :class:`~gym_newtonpf.ReachEnv` or ``scale`` is out of range.
    """

    def __init__(self, env: gym.Env[Any, Any], scale: float = DEFAULT_RESIDUAL_SCALE, gains: str = DEFAULT_GAINS) -> None:
        super().__init__(env)
        if not isinstance(env.unwrapped, ReachEnv):
            raise ValueError(f"ResidualAction needs a gym_newtonpf ReachEnv, got {type(env.unwrapped).__name__}")
        self.scale = check_in_range("scale", scale, 0.0, 2.0, low_open=True)
        self.gains = gains
        n = env.action_space.shape[0]  # type: ignore[index]
        base_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        self.observation_space = spaces.Dict({**env.observation_space.spaces, "base_action": base_space})  # type: ignore[attr-defined,assignment]
        self._base = np.zeros(n, dtype=np.float32)
        self._q = np.zeros(n)

    def _observe(self, observation: dict[str, NDArray[np.float32]]) -> tuple[dict[str, NDArray[np.float32]], float]:
        start = time.perf_counter()
        base: ReachEnv = self.env.unwrapped  # type: ignore[assignment]
        if base.field is None:
            raise RuntimeError("call reset() before step()")
        # The measured angles as the observation gives them (float32), as the expert policy reads them.
        self._q = np.asarray(observation["observation"][: base.chain.n_joints], dtype=np.float64)
        self._base = reactive_labels([base.field], self._q[None, :], base.max_joint_step, self.gains, threads=1)[0]
        return {**observation, "base_action": self._base.copy()}, time.perf_counter() - start

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        observation, info = self.env.reset(seed=seed, options=options)
        observation, _ = self._observe(observation)
        return observation, info

    def step(self, action: NDArray[np.float32]) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        start = time.perf_counter()
        base: ReachEnv = self.env.unwrapped  # type: ignore[assignment]
        correction = base.check_action(action)
        combined = np.clip(self._base + self.scale * correction, -1.0, 1.0)
        # The damper at the configuration the expert saw (the observation's), so that with r = 0 it finds the
        # expert's already damped action allowed; a cut by less than DAMPER_ROUNDING is rounding, not a cut.
        scale = damper_scale(base, self._q, combined, DAMPER_FRACTION)
        scale = 1.0 if scale > 1.0 - DAMPER_ROUNDING else scale
        filtered = (combined * scale).astype(np.float32)
        spent = time.perf_counter() - start
        observation, reward, terminated, truncated, info = self.env.step(filtered)
        observation, observe_time = self._observe(observation)
        # The expert's share of the decision: the base action for this state (computed at the previous
        # observation) and the damper on the sum.
        info["policy_time_us"] = 1e6 * (spent + observe_time)
        info["safety_filter_scale"] = scale
        return observation, float(reward), terminated, truncated, info
