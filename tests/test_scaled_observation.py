"""The scaled observation wrapper: every block divided by its physical scale, the goals and the episode untouched."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import gym_newtonpf  # noqa: F401  (registers the ids)
from agents.evaluation import ZeroPolicy, run_episode
from gym_newtonpf.scaled_observation import ScaledObservation

EASY = "NewtonPF/PlanarReachEasy-v1"


def test_each_block_is_divided_by_its_scale_and_the_goals_stay_in_metres() -> None:
    raw_env = gym.make(EASY)
    env = ScaledObservation(gym.make(EASY))
    raw, _ = raw_env.reset(seed=4)
    scaled, _ = env.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(5):
        action = rng.uniform(-1, 1, raw_env.action_space.shape).astype(np.float32)
        raw, *_ = raw_env.step(action)
        scaled, *_ = env.step(action)
    base = raw_env.unwrapped
    n, reach = base.chain.n_joints, float(base.chain.link_lengths.sum())
    vector = raw["observation"]
    np.testing.assert_allclose(scaled["observation"][:n], vector[:n] / np.pi, rtol=1e-6)
    np.testing.assert_allclose(scaled["observation"][n : 2 * n], vector[n : 2 * n] / base.max_joint_step, rtol=1e-6)
    np.testing.assert_allclose(scaled["observation"][2 * n : 2 * n + 3], vector[2 * n : 2 * n + 3] / reach, rtol=1e-6)
    np.testing.assert_allclose(scaled["observation"][2 * n + 3 :], vector[2 * n + 3 :] / base.sensing_range, rtol=1e-6)
    # The joint steps, at most max_joint_step, become order 1.
    assert 0.1 < np.abs(scaled["observation"][n : 2 * n]).max() <= 1.0 + 1e-6
    for key in ("achieved_goal", "desired_goal"):
        np.testing.assert_array_equal(scaled[key], raw[key])
    assert env.observation_space.contains(scaled)
    raw_env.close()
    env.close()


def test_an_episode_scores_the_same_through_the_wrapper() -> None:
    raw_env, env = gym.make(EASY), ScaledObservation(gym.make(EASY))
    plain = run_episode(raw_env, ZeroPolicy(raw_env), 7)
    wrapped = run_episode(env, ZeroPolicy(env), 7)
    assert {k: v for k, v in plain.__dict__.items() if k != "step_times_us"} == {
        k: v for k, v in wrapped.__dict__.items() if k != "step_times_us"
    }
    raw_env.close()
    env.close()


def test_it_refuses_another_env() -> None:
    with pytest.raises(TypeError, match="ReachEnv"):
        ScaledObservation(gym.make("Pendulum-v1"))
