"""End-effector actions (gym_newtonpf/end_effector_action.py): the damped least-squares step, bad input, the filter."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import gym_newtonpf  # noqa: F401  (registers the ids)
from agents.evaluation import wrap_env
from conftest import central_difference
from controllers.kinematics import forward_kinematics
from gym_newtonpf.end_effector_action import (
    DEFAULT_DAMPING,
    DEFAULT_SHAPE_MODES,
    EndEffectorAction,
    EndEffectorShapeAction,
    EndEffectorShapeTowardGoal,
)
from gym_newtonpf.scenes import Scene

WRAPPER = "gym_newtonpf.end_effector_action.EndEffectorAction"


def tip_jacobian(chain, q: np.ndarray) -> np.ndarray:
    """``(2, n)`` planar tip Jacobian by central differences of the forward kinematics: a second method."""
    return central_difference(lambda qq: forward_kinematics(chain, qq).ee_position[:2], q)


def test_the_joint_step_is_the_damped_least_squares_step_and_moves_the_tip_as_asked() -> None:
    env = EndEffectorAction(gym.make("NewtonPF/PlanarReachEasy-v1"), max_step=0.01, damping=0.05)
    base = env.unwrapped
    observation, _ = env.reset(seed=3)
    for _ in range(20):  # away from the stretched start, where the Jacobian has rank 1
        observation, *_ = env.step(np.array([0.5, -0.5], dtype=np.float32))
    action = np.array([0.3, -0.6], dtype=np.float32)
    q = base.joint_angles.copy()
    jacobian = tip_jacobian(base.chain, q)
    wanted = 0.01 * action.astype(np.float64)
    expected = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + 0.05**2 * np.eye(2), wanted)
    assert np.abs(expected).max() < base.max_joint_step  # small enough that the bound does not scale it
    np.testing.assert_allclose(env.action(action) * base.max_joint_step, expected, rtol=1e-5, atol=1e-9)
    before = observation["achieved_goal"][:2].astype(np.float64)
    observation, *_ = env.step(action)
    moved = observation["achieved_goal"][:2] - before
    # Damping shortens the displacement a little, and does not turn it much.
    assert 0.8 < np.linalg.norm(moved) / np.linalg.norm(wanted) <= 1.01
    assert moved @ wanted / (np.linalg.norm(moved) * np.linalg.norm(wanted)) > 0.99
    env.close()


def test_a_large_tip_step_is_bounded_per_joint_keeping_its_direction() -> None:
    env = EndEffectorAction(gym.make("NewtonPF/PlanarReachEasy-v1"), max_step=0.5, damping=0.01)
    base = env.unwrapped
    env.reset(seed=3)
    for _ in range(10):
        env.step(np.array([1.0, 0.0], dtype=np.float32))
    action = np.array([-1.0, 1.0], dtype=np.float32)
    jacobian = tip_jacobian(base.chain, base.joint_angles)
    unbounded = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + 0.01**2 * np.eye(2), 0.5 * action)
    joints = env.action(action)
    assert np.abs(joints).max() == pytest.approx(1.0)
    np.testing.assert_allclose(joints, unbounded / np.abs(unbounded).max(), rtol=1e-5, atol=1e-6)
    env.close()


def test_bad_actions_and_parameters_raise_errors_that_name_them() -> None:
    env = EndEffectorAction(gym.make("NewtonPF/PlanarReachEasy-v1"))
    env.reset(seed=0)
    assert env.action_space.shape == (2,)
    for bad in (np.zeros(3), np.array([1.5, 0.0]), np.array([np.nan, 0.0])):
        with pytest.raises(ValueError, match=r"action must be a finite \(2,\) array in \[-1, 1\]"):
            env.step(bad.astype(np.float32))
    with pytest.raises(ValueError, match=r"max_step must be > 0, got 0\.0"):
        EndEffectorAction(gym.make("NewtonPF/PlanarReachEasy-v1"), max_step=0.0)
    with pytest.raises(ValueError, match=r"damping must be > 0, got -1\.0"):
        EndEffectorAction(gym.make("NewtonPF/PlanarReachEasy-v1"), damping=-1)
    with pytest.raises(TypeError, match="EndEffectorAction wraps a gym_newtonpf ReachEnv, got"):
        EndEffectorAction(gym.make("Pendulum-v1"))
    with pytest.raises(TypeError, match="EndEffectorShapeTowardGoal wraps a gym_newtonpf ReachEnv, got"):
        EndEffectorShapeTowardGoal(gym.make("Pendulum-v1"))
    env.close()


def test_an_arm_that_leaves_the_plane_is_refused_by_name() -> None:
    env = gym.make("NewtonPF/PlanarReachEasy-v1")
    tilted = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # 90 degrees about x: joints turn about -y
    env.unwrapped.chain = dataclasses.replace(env.unwrapped.chain, base_rotation=tilted)  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="EndEffectorShapeTowardGoal needs a planar arm"):
        EndEffectorShapeTowardGoal(env)
    env.close()


def test_the_safety_filter_judges_the_joint_action_inside_the_wrapper() -> None:
    env = wrap_env(gym.make("NewtonPF/PlanarReachEasy-v1"), WRAPPER, safety_filter=True)
    assert isinstance(env, EndEffectorAction) and env.action_space.shape == (2,)
    scales = []
    for seed in range(3):
        observation, _ = env.reset(seed=seed)
        while True:  # straight at the goal, whatever is in the way
            heading = (observation["desired_goal"] - observation["achieved_goal"])[:2] / 0.02
            observation, _, terminated, truncated, info = env.step(np.clip(heading, -1, 1).astype(np.float32))
            scales.append(info["safety_filter_scale"])
            assert not info["collision"]
            if terminated or truncated:
                break
    assert min(scales) < 1.0  # the filter acted on the resolved joint steps
    env.close()


def test_shape_modes_bend_the_arm_in_the_tips_null_space() -> None:
    env = EndEffectorAction(gym.make("NewtonPF/PlanarReachEasy-v1"), shape_modes=3)
    base = env.unwrapped
    assert env.action_space.shape == (5,)
    env.reset(seed=3)
    for _ in range(20):  # away from the stretched start, where the Jacobian has rank 1
        env.step(np.array([0.5, -0.5, 0.0, 0.0, 0.0], dtype=np.float32))
    n = base.chain.n_joints
    # A cosine basis: mode 0 curls every joint alike, and the modes are orthogonal.
    np.testing.assert_allclose(env.modes[:, 0], np.ones(n))
    gram = env.modes.T @ env.modes
    np.testing.assert_allclose(gram - np.diag(np.diag(gram)), 0.0, atol=1e-12)
    action = np.array([0.2, -0.1, 0.05, -0.05, 0.03], dtype=np.float32)
    jacobian = tip_jacobian(base.chain, base.joint_angles)
    pseudo_inverse = jacobian.T @ np.linalg.inv(jacobian @ jacobian.T + DEFAULT_DAMPING**2 * np.eye(2))
    bend = base.max_joint_step * (env.modes @ action[2:].astype(np.float64))
    expected = pseudo_inverse @ (0.02 * action[:2].astype(np.float64)) + bend - pseudo_inverse @ (jacobian @ bend)
    assert np.abs(expected).max() < base.max_joint_step  # small enough that the bound does not scale it
    np.testing.assert_allclose(env.action(action) * base.max_joint_step, expected, rtol=1e-5, atol=1e-9)
    # The bend alone moves the joints but leaves the tip still to first order: a hundredth of what it would move it.
    only_bend = env.action(np.array([0.0, 0.0, 0.05, -0.05, 0.03], dtype=np.float32)) * base.max_joint_step
    assert np.linalg.norm(only_bend) > 0.5 * np.linalg.norm(bend)
    assert np.linalg.norm(jacobian @ only_bend) < 0.01 * np.linalg.norm(jacobian @ bend)
    env.close()


def test_shape_modes_out_of_range_raise_errors_that_name_them() -> None:
    for bad in (-1, 16, 2.5, True):
        with pytest.raises(ValueError, match=r"shape_modes must be an integer in \[0, 15\]"):
            EndEffectorAction(gym.make("NewtonPF/PlanarReachEasy-v1"), shape_modes=bad)
    env = EndEffectorShapeAction(gym.make("NewtonPF/PlanarReachEasy-v1"))
    env.reset(seed=0)
    assert env.action_space.shape == (2 + DEFAULT_SHAPE_MODES,)
    with pytest.raises(ValueError, match=r"action must be a finite \(6,\) array in \[-1, 1\]"):
        env.step(np.zeros(2, dtype=np.float32))
    env.close()


def test_toward_goal_adds_the_action_to_a_straight_step_at_the_goal_and_walks_there_with_zero_action() -> None:
    env = EndEffectorAction(gym.make("NewtonPF/PlanarReachEasy-v1", n_obstacles=0), max_step=0.01, toward_goal=True)
    base = env.unwrapped
    observation, _ = env.reset(seed=3)
    for _ in range(20):  # away from the stretched start, where the Jacobian has rank 1
        observation, *_ = env.step(np.array([0.5, -0.5], dtype=np.float32))
    action = np.array([0.3, -0.6], dtype=np.float32)
    jacobian = tip_jacobian(base.chain, base.joint_angles)
    to_goal = (observation["desired_goal"] - observation["achieved_goal"])[:2].astype(np.float64)
    assert np.linalg.norm(to_goal) > 0.01  # far enough that the script's step is cut to max_step
    wanted = 0.01 * to_goal / np.linalg.norm(to_goal) + 0.01 * action.astype(np.float64)
    expected = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + DEFAULT_DAMPING**2 * np.eye(2), wanted)
    assert np.abs(expected).max() < base.max_joint_step
    np.testing.assert_allclose(env.action(action) * base.max_joint_step, expected, rtol=1e-5, atol=1e-8)
    # With nothing in the way, the zero action alone reaches the goal.
    for _ in range(300):
        observation, _, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        if terminated or truncated:
            break
    assert info["is_success"]
    # Within max_step of the goal the script asks for the whole remaining displacement, not max_step of it.
    q = base.joint_angles.copy()
    tip = forward_kinematics(base.chain, q).ee_position
    near = tip + np.array([0.004, -0.003, 0.0])
    env.reset(options={"scene": Scene("near", near, (), q)})
    jacobian = tip_jacobian(base.chain, q)
    expected = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + DEFAULT_DAMPING**2 * np.eye(2), near[:2] - tip[:2])
    np.testing.assert_allclose(env.action(np.zeros(2, dtype=np.float32)) * base.max_joint_step, expected, rtol=1e-5, atol=1e-9)
    env.close()
    with pytest.raises(ValueError, match="toward_goal must be True or False, got 1"):
        EndEffectorAction(gym.make("NewtonPF/PlanarReachEasy-v1"), toward_goal=1)  # type: ignore[arg-type]
    shaped = EndEffectorShapeTowardGoal(gym.make("NewtonPF/PlanarReachEasy-v1"))
    assert shaped.toward_goal and shaped.shape_modes == DEFAULT_SHAPE_MODES and shaped.action_space.shape == (6,)
    shaped.close()
