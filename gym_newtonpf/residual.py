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
expert saw), which scales the sum down until no tick closes more than half of
any gap, as the expert's own action always is.

**The correction keeps a security distance.** :math:`D` alone lets a correction
that keeps pushing halve a gap every tick until contact, which the environment
counts as a collision (a third of residual SAC's early episodes ended so). So
before :math:`D`, the correction is shortened to :math:`t\,\kappa\,r`, with the
largest :math:`t \in [0, 1]` (by bisection) for which the damper with the
security distance :math:`d_s` (``security_distance``, the safety filter's 5 mm)
scales the sum by no less than it scales :math:`a_N` alone (and by 1 where
:math:`a_N` passes it whole): relative to its bound :math:`\eta \max(c - d_s, 0)`, the
sum may close no gap faster than :math:`a_N` closes its most pressed one. That
test is first-order, and inside :math:`d_s` a correction that moves a link along
its obstacle passes it while its curvature closes the gap (a residual SAC
correction took a gap from 0.22 mm to 4 µm in one tick, and the arm touched the
obstacle 90 ticks later). So :math:`t` must also pass at the step's end: each
link's gap there must be at least :math:`\min(c_i^N, d_s)`, where
:math:`c_i^N` is its gap at the end of :math:`a_N`'s step alone. Within
:math:`d_s` the correction may leave no link closer than the expert would. Where
:math:`a_N` itself presses a gap inside :math:`d_s` (its scale is 0) the
correction is dropped. ``info["residual_fraction"]`` reports :math:`t`.

With :math:`r = 0` the env behaves exactly as the reactive expert, so training
starts from the expert's success rather than from a random arm.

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

from controllers._validation import check_in_range, check_non_negative
from gym_newtonpf.expert import DAMPER_FRACTION, DEFAULT_GAINS, OBSERVED_ANGLE_ERROR, reactive_labels
from gym_newtonpf.reach_env import ReachEnv, unwrapped_reach_env
from gym_newtonpf.safety_filter import SECURITY_DISTANCE, damper_scale

#: A damper scale above ``1 - DAMPER_ROUNDING`` counts as 1: the float32 rounding of an action (about 6e-8), not a cut.
DAMPER_ROUNDING = 1e-6
#: Default :math:`\kappa`: the correction can at most half-reverse a saturated expert action.
DEFAULT_RESIDUAL_SCALE = 0.5
#: Bisection steps for the correction's fraction :math:`t`: it is found to within 2**-12 of its largest allowed value.
FRACTION_BISECTIONS = 12


class ResidualAction(gym.Wrapper[dict[str, NDArray[np.float32]], NDArray[np.float32], Any, NDArray[np.float32]]):
    """The agent's action is a correction to the reactive Newton expert's (module docstring).

    Args:
        env: One of our envs, wrapped or not.
        scale: :math:`\\kappa \\in (0, 2]`, the correction's weight.
        gains: The expert's gains (``"margin"`` or ``"paper"``).
        security_distance: :math:`d_s \\ge 0` [m], the gap a correction may not push towards faster than the
            expert does (module docstring).

    Raises:
        TypeError: If ``env`` is not a :class:`~gym_newtonpf.ReachEnv`.
        ValueError: If ``scale`` is out of range or ``security_distance`` is negative.
    """

    def __init__(
        self,
        env: gym.Env[Any, Any],
        scale: float = DEFAULT_RESIDUAL_SCALE,
        gains: str = DEFAULT_GAINS,
        security_distance: float = SECURITY_DISTANCE,
    ) -> None:
        super().__init__(env)
        self._reach_env = unwrapped_reach_env(env, type(self).__name__)
        self.scale = check_in_range("scale", scale, 0.0, 2.0, low_open=True)
        self.gains = gains
        self.security_distance = check_non_negative("security_distance", security_distance)
        n = env.action_space.shape[0]  # type: ignore[index]
        base_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        self.observation_space = spaces.Dict({**env.observation_space.spaces, "base_action": base_space})  # type: ignore[attr-defined,assignment]
        self._base = np.zeros(n, dtype=np.float32)
        self._q = np.zeros(n)

    def _observe(self, observation: dict[str, NDArray[np.float32]]) -> tuple[dict[str, NDArray[np.float32]], float]:
        start = time.perf_counter()
        base = self._reach_env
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
        base = self._reach_env
        correction = base.check_action(action)
        fraction = self._correction_fraction(base, correction)
        combined = np.clip(self._base + fraction * self.scale * correction, -1.0, 1.0)
        # The damper at the configuration the expert saw (the observation's), so that with r = 0 it finds the
        # expert's already damped action allowed; a cut by less than DAMPER_ROUNDING is rounding, not a cut.
        scale = damper_scale(base, self._q, combined, DAMPER_FRACTION, angle_error=OBSERVED_ANGLE_ERROR)
        scale = 1.0 if scale > 1.0 - DAMPER_ROUNDING else scale
        filtered = (combined * scale).astype(np.float32)
        spent = time.perf_counter() - start
        observation, reward, terminated, truncated, info = self.env.step(filtered)
        observation, observe_time = self._observe(observation)
        # The expert's share of the decision: the base action for this state (computed at the previous
        # observation) and the damper on the sum.
        info["policy_time_us"] = 1e6 * (spent + observe_time)
        info["safety_filter_scale"] = scale
        info["residual_fraction"] = fraction
        return observation, float(reward), terminated, truncated, info

    def _correction_fraction(self, base: ReachEnv, correction: NDArray[np.float64]) -> float:
        """The largest :math:`t \\in [0, 1]` the security distance allows the correction (module docstring)."""
        if not correction.any():
            return 1.0

        def command(t: float) -> NDArray[np.float64]:
            return np.clip(self._base + t * self.scale * correction, -1.0, 1.0)

        def secured(t: float) -> float:
            return damper_scale(
                base, self._q, command(t), DAMPER_FRACTION, self.security_distance, angle_error=OBSERVED_ANGLE_ERROR
            )

        floor = secured(0.0) - DAMPER_ROUNDING  # the damper's scale is at most 1
        if floor <= 0.0:
            return 0.0
        # Each link's gap the sum must keep at its step's end (module docstring): the expert's own, up to d_s.
        kept = np.minimum(self._end_gaps(base, self._base), self.security_distance)

        def passes(t: float) -> bool:
            return secured(t) >= floor and bool(np.all(self._end_gaps(base, command(t)) >= kept))

        if passes(1.0):
            return 1.0
        # Bisection keeps a fraction known to pass (t = 0 is the expert's own action, which does), so the result
        # passes even where the tests are not monotone in t.
        passing, failing = 0.0, 1.0
        for _ in range(FRACTION_BISECTIONS):
            middle = 0.5 * (passing + failing)
            if passes(middle):
                passing = middle
            else:
                failing = middle
        return passing

    def _end_gaps(self, base: ReachEnv, command: NDArray[np.float64]) -> NDArray[np.float64]:
        """``(n,)`` each link's gap :math:`\\rho - \\rho_0` [m] at the end of the step ``command`` from the observed angles."""
        assert base.field is not None  # _observe has checked
        end = self._q + base.chain.stop_at_limits(self._q, command * base.max_joint_step)
        distances = base.field.compute_obstacle_distances(end)
        return distances.min(axis=1, initial=np.inf) - base.field.params.obstacles.rho0  # type: ignore[no-any-return]
