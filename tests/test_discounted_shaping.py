"""The training reward whose shaping is potential-based at the learner's discount (gym_newtonpf/discounted_shaping.py)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import gym_newtonpf  # noqa: F401  (registers the ids)
from agents.evaluation import wrap_env
from gym_newtonpf.discounted_shaping import DiscountedShaping
from gym_newtonpf.end_effector_action import EndEffectorShapeTowardGoal
from gym_newtonpf.reward import shortfall
from gym_newtonpf.safety_filter import SafetyFilter

EASY = "NewtonPF/PlanarReachEasy-v1"


def _potential(env: gym.Env, info: dict) -> float:
    # Phi = -(d / L + w_c s), from the env's own distance rather than the wrapper's reading of the observation.
    params = env.unwrapped.reward_params
    short = float(shortfall(np.array([info["min_clearance"]]), params.safety_margin)[0])
    return -(info["distance_to_goal"] / params.distance_scale + params.clearance_weight * short)


@pytest.mark.parametrize("gamma", [0.9, 0.99])
@pytest.mark.parametrize(("seed", "succeeds"), [(900_000, False), (900_003, True)])
def test_the_shaped_return_telescopes_to_the_potential_difference(gamma: float, seed: int, succeeds: bool) -> None:
    """Ng et al.'s property: sum_t gamma^t (gamma Phi_{t+1} - Phi_t) = gamma^T Phi_T - Phi_0, bonus and penalty aside."""
    # The tip script behind the filter: on scene 900,000 it presses an obstacle at the filter's 5 mm, inside the
    # 2 cm margin, for most of the 200 ticks looked at, so both parts of the potential move; on 900,003 it reaches the goal
    # with a link inside the margin, so the last step holds the bonus and a terminal potential that is not 0.
    env = DiscountedShaping(EndEffectorShapeTowardGoal(SafetyFilter(gym.make(EASY))), gamma)
    _, info = env.reset(seed=seed)
    phi = _potential(env, info)
    phi_0, discounted, discount = phi, 0.0, 1.0
    terminated = truncated = False
    steps, in_margin = 0, 0
    while not (terminated or truncated) and steps < 200:
        _, reward, terminated, truncated, info = env.step(np.zeros(6, dtype=np.float32))
        params = env.params
        sparse_part = params.success_bonus * float(info["is_success"]) - params.collision_penalty * float(info["collision"])
        discounted += discount * (float(reward) - sparse_part)
        discount *= gamma
        phi = _potential(env, info)
        in_margin += info["min_clearance"] < params.safety_margin
        steps += 1
    assert steps > 10 and in_margin > 0
    assert terminated == succeeds and info["is_success"] == succeeds
    if succeeds:
        assert info["min_clearance"] < env.params.safety_margin
    # Without the correction the env's own terms would miss by (1 - gamma) * sum_t gamma^t (d_t / L + w_c s_t):
    # by tenths without the distance part, by hundredths without the clearance part. The env measures d from the
    # same float32 goals, so only rounding is left.
    assert discounted == pytest.approx(discount * phi - phi_0, abs=1e-9)
    env.close()


#: The shaping on the goal script, as a config writes it (rl-baselines3-zoo's list form).
CONFIG_WRAPPERS = [
    "gym_newtonpf.end_effector_action.EndEffectorShapeTowardGoal",
    {"gym_newtonpf.discounted_shaping.DiscountedShaping": {"gamma": 0.99}},
]


def test_a_configs_wrapper_list_is_the_composed_wrappers() -> None:
    composed = DiscountedShaping(EndEffectorShapeTowardGoal(SafetyFilter(gym.make(EASY))), 0.99)
    listed = wrap_env(gym.make(EASY), CONFIG_WRAPPERS, safety_filter=True)
    plain = EndEffectorShapeTowardGoal(SafetyFilter(gym.make(EASY)))
    assert isinstance(listed, DiscountedShaping) and listed.gamma == 0.99
    assert isinstance(listed.env, EndEffectorShapeTowardGoal) and isinstance(listed.env.env, SafetyFilter)
    for env in (composed, listed, plain):
        env.reset(seed=5)
    rng = np.random.default_rng(1)
    for _ in range(20):
        action = rng.uniform(-1, 1, 6).astype(np.float32)
        a, ra, *ends_a, info_a = composed.step(action)
        b, rb, *ends_b, info_b = listed.step(action)
        c, rc, *ends_c, info_c = plain.step(action)
        assert ra == rb
        assert rb > rc  # the correction is >= 0, and > 0 while the tip is away from the goal
        assert ends_a == ends_b == ends_c
        for key in ("observation", "achieved_goal", "desired_goal"):
            np.testing.assert_array_equal(a[key], b[key])
            np.testing.assert_array_equal(b[key], c[key])
        for key in ("is_success", "collision", "min_clearance", "distance_to_goal"):
            assert info_a[key] == info_b[key] == info_c[key]
    for env in (composed, listed, plain):
        env.close()


def test_a_sparse_reward_passes_unchanged() -> None:
    raw, env = gym.make(EASY, reward_type="sparse"), DiscountedShaping(gym.make(EASY, reward_type="sparse"), 0.9)
    raw.reset(seed=2)
    env.reset(seed=2)
    rng = np.random.default_rng(2)
    for _ in range(10):
        action = rng.uniform(-1, 1, raw.action_space.shape).astype(np.float32)
        assert raw.step(action)[1] == env.step(action)[1]
    raw.close()
    env.close()


def test_bad_gamma_and_another_env_are_refused() -> None:
    with pytest.raises(ValueError, match=r"gamma must lie in \(0.0, 1.0\], got 1.5"):
        DiscountedShaping(gym.make(EASY), 1.5)
    with pytest.raises(ValueError, match=r"gamma must lie in \(0.0, 1.0\], got 0.0"):
        DiscountedShaping(gym.make(EASY), 0.0)
    with pytest.raises(TypeError, match="DiscountedShaping wraps a gym_newtonpf ReachEnv, got"):
        DiscountedShaping(gym.make("Pendulum-v1"), 0.99)
