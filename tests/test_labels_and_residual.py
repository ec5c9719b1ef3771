"""Batched expert labels equal the expert policy's actions; the residual wrapper starts exactly at the expert."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import gym_newtonpf  # noqa: F401  (registers the ids)
from controllers.batch import bounded_newton_steps
from gym_newtonpf.expert import ControllerPolicy, reactive_labels
from gym_newtonpf.residual import ResidualAction


def visited_states(env: gym.Env, gains: str, episodes: int = 6, noise: float = 0.4) -> tuple[list, np.ndarray, np.ndarray]:
    """States a noisy expert visits on several scenes, with the reactive expert's action at each."""
    policy = ControllerPolicy(env, "newton", lookahead=0, gains=gains)
    rng = np.random.default_rng(0)
    fields, states, actions = [], [], []
    for seed in range(episodes):
        observation, _ = env.reset(seed=seed)
        for _ in range(80):
            action, _ = policy.predict(observation)
            fields.append(env.unwrapped.field)
            states.append(np.asarray(observation["observation"][:15], dtype=np.float64))
            actions.append(action)
            noisy = np.clip(action + noise * rng.standard_normal(15), -1, 1).astype(np.float32)
            observation, _, terminated, truncated, _ = env.step(noisy)
            if terminated or truncated:
                break
    return fields, np.array(states), np.array(actions)


@pytest.mark.parametrize("gains", ["margin", "paper"])
def test_batched_labels_equal_the_expert_policy_bit_for_bit(gains: str) -> None:
    env = gym.make("NewtonPF/PlanarReach-v1")
    fields, states, expected = visited_states(env, gains)
    assert len(fields) > 50 and len({id(f) for f in fields}) == 6  # many states, on six scenes
    for threads in (1, 2):
        np.testing.assert_array_equal(reactive_labels(fields, states, env.unwrapped.max_joint_step, gains, threads), expected)
    env.close()


def test_batched_labels_stop_at_joint_limits_and_give_zero_inside_a_zone() -> None:
    env = gym.make("NewtonPF/PlanarReachTest2-v1")
    env.reset(seed=0)
    policy = ControllerPolicy(env, "newton", lookahead=0)
    field = env.unwrapped.field
    limit = env.unwrapped.chain.joint_limits[0, 1]
    at_limit = np.zeros(15)
    at_limit[0] = limit - 1e-4  # the base joint next to its limit: the bounded step stops it there
    observation, _ = env.reset(seed=0, options={"start": at_limit})
    expected, _ = policy.predict(observation)
    q = np.asarray(observation["observation"][:15], dtype=np.float64)
    got = reactive_labels([field], q[None, :], env.unwrapped.max_joint_step)[0]
    np.testing.assert_array_equal(got, expected)
    assert q[0] + got[0] * env.unwrapped.max_joint_step <= limit
    # A configuration inside a forbidden zone: the policy would act with zeros, and so does the batch.
    inside = next(
        np.array([angle] + [0.0] * 14)
        for angle in np.linspace(-np.pi, np.pi, 2001)
        if field.compute_obstacle_distances(np.array([angle] + [0.0] * 14)).min() < field.params.obstacles.rho0
    )
    steps = bounded_newton_steps([field, field], np.stack([q, inside]), 0.02)
    assert np.any(steps[0] != 0.0) and np.all(steps[1] == 0.0)
    env.close()


def test_batched_labels_refuse_bad_input_with_the_bad_value() -> None:
    env = gym.make("NewtonPF/PlanarReach-v1")
    env.reset(seed=0)
    field = env.unwrapped.field
    with pytest.raises(ValueError, match=r"q must be \(B, n\) with B = len\(fields\) = 2, got shape \(1, 15\)"):
        bounded_newton_steps([field, field], np.zeros((1, 15)), 0.02)
    with pytest.raises(ValueError, match="q must be finite"):
        bounded_newton_steps([field], np.full((1, 15), np.nan), 0.02)
    with pytest.raises(ValueError, match="fields\\[0\\] has 15 joints but q has 3 columns"):
        bounded_newton_steps([field], np.zeros((1, 3)), 0.02)
    with pytest.raises(ValueError, match="max_joint_step"):
        bounded_newton_steps([field], np.zeros((1, 15)), -1.0)
    with pytest.raises(ValueError, match="fields must hold PotentialField objects, got str"):
        reactive_labels(["scene"], np.zeros((1, 15)), 0.02)  # type: ignore[list-item]
    env.close()


def test_a_zero_residual_is_exactly_the_reactive_expert() -> None:
    plain, residual = gym.make("NewtonPF/PlanarReach-v1"), ResidualAction(gym.make("NewtonPF/PlanarReach-v1"))
    policy = ControllerPolicy(plain, "newton", lookahead=0)
    assert "base_action" in residual.observation_space.spaces
    for seed in range(4):
        observation, _ = plain.reset(seed=seed)
        wrapped, _ = residual.reset(seed=seed)
        while True:
            action, _ = policy.predict(observation)
            np.testing.assert_array_equal(wrapped["base_action"], action)
            observation, reward, terminated, truncated, _ = plain.step(action)
            wrapped, wrapped_reward, *ends, wrapped_info = residual.step(np.zeros(15, dtype=np.float32))
            np.testing.assert_array_equal(wrapped["observation"], observation["observation"])
            assert wrapped_reward == reward and wrapped_info["safety_filter_scale"] == 1.0
            assert wrapped_info["policy_time_us"] > 0.0
            if terminated or truncated:
                assert ends == [terminated, truncated]
                break
    plain.close()
    residual.close()


def test_a_residual_correction_changes_the_action_and_passes_the_damper() -> None:
    plain, residual = gym.make("NewtonPF/PlanarReach-v1"), ResidualAction(gym.make("NewtonPF/PlanarReach-v1"), scale=1.0)
    policy = ControllerPolicy(plain, "newton", lookahead=0)
    observation, _ = plain.reset(seed=0)
    residual.reset(seed=0)
    action, _ = policy.predict(observation)
    observation, *_ = plain.step(action)
    wrapped, *_ = residual.step(np.full(15, 0.5, dtype=np.float32))
    assert np.abs(wrapped["observation"][:15] - observation["observation"][:15]).max() > 1e-3
    rng = np.random.default_rng(1)
    scales, fractions = [], []
    for seed in range(3):
        residual.reset(seed=seed)
        while True:
            *_, terminated, truncated, info = residual.step(rng.uniform(-1, 1, 15).astype(np.float32))
            scales.append(info["safety_filter_scale"])
            fractions.append(info["residual_fraction"])
            if terminated or truncated:
                break
    assert all(0.0 <= s <= 1.0 for s in scales)
    assert min(fractions) < 1.0 and all(0.0 <= t <= 1.0 for t in fractions)  # random corrections get cut near obstacles
    with pytest.raises(ValueError, match="scale"):
        ResidualAction(gym.make("NewtonPF/PlanarReach-v1"), scale=0.0)
    with pytest.raises(ValueError, match=r"security_distance must be >= 0, got -0\.001"):
        ResidualAction(gym.make("NewtonPF/PlanarReach-v1"), security_distance=-0.001)
    with pytest.raises(ValueError, match="action"):
        residual.step(np.full(15, 2.0, dtype=np.float32))
    with pytest.raises(TypeError, match="ResidualAction wraps a gym_newtonpf ReachEnv, got CartPoleEnv"):
        ResidualAction(gym.make("CartPole-v1"))
    plain.close()
    residual.close()


def test_a_correction_that_keeps_pushing_is_held_at_the_security_distance() -> None:
    from controllers.damper import compute_gap_rows
    from gym_newtonpf.safety_filter import SECURITY_DISTANCE

    closest = {}
    for security in (0.0, SECURITY_DISTANCE):
        env = ResidualAction(gym.make("NewtonPF/PlanarReach-v1"), scale=1.0, security_distance=security)
        base = env.unwrapped
        env.reset(seed=900_003)
        for _ in range(150):
            # The correction drives full speed straight at the nearest obstacle, every tick.
            gaps, rows = compute_gap_rows(base.field, base.joint_angles)
            _, _, terminated, truncated, info = env.step(np.sign(rows[int(np.argmin(gaps))]).astype(np.float32))
            if terminated or truncated:
                break
        assert not info["collision"]
        closest[security] = info["episode_min_clearance"]
        env.close()
    # The damper alone lets the gap halve each tick, towards contact; the security distance stops it short.
    assert closest[0.0] < 0.02 * SECURITY_DISTANCE and closest[SECURITY_DISTANCE] >= 0.5 * SECURITY_DISTANCE, closest


def test_a_correction_along_an_obstacle_leaves_no_link_closer_than_the_expert_would() -> None:
    from controllers.damper import compute_gap_rows
    from gym_newtonpf.safety_filter import SECURITY_DISTANCE

    env = ResidualAction(gym.make("NewtonPF/PlanarReach-v1"), scale=1.0)
    base = env.unwrapped
    env.reset(seed=900_003)
    rho0 = base.field.params.obstacles.rho0

    def link_gaps(q: np.ndarray) -> np.ndarray:
        return base.field.compute_obstacle_distances(q).min(axis=1) - rho0

    rng = np.random.default_rng(0)
    shortfalls = []
    for tick in range(200):
        gaps, rows = compute_gap_rows(base.field, base.joint_angles)
        row = rows[int(np.argmin(gaps))]
        if tick < 60:  # push to the security distance first
            correction = np.sign(row)
        else:  # then random corrections that neither close nor open the nearest gap to first order
            correction = rng.uniform(-1, 1, 15)
            correction -= (correction @ row) / (row @ row) * row
            correction /= np.abs(correction).max()
        q, expert = env._q.copy(), env._base.astype(np.float64)
        expert_end = link_gaps(q + base.chain.stop_at_limits(q, expert * base.max_joint_step))
        *_, terminated, truncated, info = env.step(correction.astype(np.float32))
        if info["safety_filter_scale"] == 1.0:  # the step the guard judged is the one the arm made
            shortfalls.append((np.minimum(expert_end, SECURITY_DISTANCE) - link_gaps(base.joint_angles)).max())
        assert not (terminated or truncated)
    # Within d_s no link ends a tick closer than the expert's own step would leave it (the first-order guard alone
    # let the curvature of such corrections take 0.8 mm); 1 µm allows PyBullet's tracking of the targets.
    assert len(shortfalls) > 100 and max(shortfalls) < 1e-6, max(shortfalls)
    env.close()


def test_the_obstacle_list_option_lists_every_obstacle_and_keeps_the_default_observation() -> None:
    from stable_baselines3.common.env_checker import check_env

    plain = gym.make("NewtonPF/PlanarReachHard-v1")
    listed = gym.make("NewtonPF/PlanarReachHard-v1", obstacle_slots=20)
    check_env(listed.unwrapped)
    assert set(plain.observation_space.spaces) == {"observation", "achieved_goal", "desired_goal"}
    observation, _ = plain.reset(seed=5)
    with_list, _ = listed.reset(seed=5)
    np.testing.assert_array_equal(observation["observation"], with_list["observation"])
    rows = with_list["obstacles"].reshape(20, 5)
    obstacles = listed.unwrapped.scene.obstacles
    assert rows.shape == (20, 5) and rows[:, 4].sum() == len(obstacles) and not rows[len(obstacles) :].any()
    listed_spheres = sorted(tuple(np.round(row[:4], 5)) for row in rows[: len(obstacles)])
    scene_spheres = sorted(tuple(np.round(np.r_[o.center, o.radius].astype(np.float32), 5)) for o in obstacles)
    assert listed_spheres == scene_spheres
    distances = np.linalg.norm(rows[: len(obstacles), :3], axis=1)
    assert np.all(np.diff(distances) >= 0)  # nearest the base first
    stepped, *_ = listed.step(np.zeros(15, dtype=np.float32))
    np.testing.assert_array_equal(stepped["obstacles"].reshape(20, 5), rows)  # static for the episode
    with pytest.raises(ValueError, match="obstacle_slots must be at least the scenes' 16 obstacles"):
        gym.make("NewtonPF/PlanarReachHard-v1", obstacle_slots=8)
    with pytest.raises(ValueError, match="obstacle_slots must be at least the scene's 10 obstacles"):
        gym.make("NewtonPF/PlanarReachTest2-v1", obstacle_slots=4)
    plain.close()
    listed.close()


def test_the_gap_rows_option_gives_the_dampers_geometry_and_keeps_the_default_observation() -> None:
    from stable_baselines3.common.env_checker import check_env

    from controllers.damper import compute_gap_rows

    plain = gym.make("NewtonPF/PlanarReach-v1")
    env = gym.make("NewtonPF/PlanarReach-v1", gap_rows=True)
    check_env(env.unwrapped)
    observation, _ = plain.reset(seed=5)
    with_rows, _ = env.reset(seed=5)
    np.testing.assert_array_equal(observation["observation"], with_rows["observation"])
    assert "gap_rows" not in observation
    base = env.unwrapped
    for _ in range(3):
        gaps, rows = compute_gap_rows(base.field, base.joint_angles)
        in_range = gaps <= base.sensing_range
        expected = np.where(in_range[:, None], rows * base.max_joint_step, 0.0).astype(np.float32)
        np.testing.assert_array_equal(with_rows["gap_rows"].reshape(15, 15), expected)
        assert in_range.any() and not in_range.all()  # some links sense an obstacle, some do not
        assert env.observation_space["gap_rows"].contains(with_rows["gap_rows"])
        with_rows, *_ = env.step(np.full(15, 0.3, dtype=np.float32))
    with pytest.raises(ValueError, match="gap_rows must be True or False, got 'yes'"):
        gym.make("NewtonPF/PlanarReach-v1", gap_rows="yes")
    plain.close()
    env.close()


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_a_residual_run_starts_with_a_zero_correction(tmp_path: Path, algo: str) -> None:
    from stable_baselines3 import PPO, SAC, TD3

    from agents.training import Run, RunSpec, zero_final_action_layer
    from agents.zoo_config import config_path

    env = ResidualAction(gym.make("NewtonPF/PlanarReachEasy-v1"))
    observation, _ = env.reset(seed=0)
    if algo == "td3":  # no shipped residual TD3 config: the helper on SB3's own TD3
        model = TD3("MultiInputPolicy", env, seed=0, device="cpu")
        before, _ = model.predict(observation, deterministic=True)
        zero_final_action_layer(model)
    else:
        run = Run(RunSpec(algo, "NewtonPF/PlanarReachEasy-v1", 0, tmp_path / algo, config=config_path(f"residual_{algo}")))
        vec_env = run._make_vec_env()
        model = run._new_model(vec_env)
        plain = {"ppo": PPO, "sac": SAC}[algo]("MultiInputPolicy", env, seed=0, device="cpu")
        before, _ = plain.predict(observation, deterministic=True)
    correction, _ = model.predict(observation, deterministic=True)
    assert np.abs(before).max() > 1e-3 or algo == "ppo"  # SB3's own start corrects (PPO's only a little)
    np.testing.assert_array_equal(correction, np.zeros(15, dtype=np.float32))
    if algo == "td3":
        import torch

        for name, weights in model.actor_target.state_dict().items():
            assert torch.equal(weights, model.actor.state_dict()[name]), name
    env.close()
