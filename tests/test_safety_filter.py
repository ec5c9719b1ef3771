"""The safety filter: the expert's velocity damper for any policy."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from agents.evaluation import RandomPolicy
from controllers.damper import compute_gap_rows
from gym_newtonpf.expert import DAMPER_FRACTION
from gym_newtonpf.safety_filter import SECURITY_DISTANCE, SafetyFilter


def assert_within_the_damper_bound(base: Any, filtered: np.ndarray) -> None:
    """The damper's promise for ``filtered`` at ``base``'s state, checked by a second method: the gaps' rates of
    change by central differences of the distances."""
    q, step = base.joint_angles, filtered.astype(np.float64) * base.max_joint_step
    gaps = base.field.compute_obstacle_distances(q) - base.potential_params.obstacles.rho0
    h = 1e-4
    rate = (base.field.compute_obstacle_distances(q + h * step) - base.field.compute_obstacle_distances(q - h * step)) / (2 * h)
    assert np.all(-rate <= DAMPER_FRACTION * np.maximum(gaps - SECURITY_DISTANCE, 0.0) + 1e-6)


def test_a_safe_action_passes_unchanged() -> None:
    env = SafetyFilter(gym.make("NewtonPF/PlanarReachTest2-v1"))
    env.reset(seed=0)
    for action in (np.zeros(15, dtype=np.float32), np.full(15, 1e-3, dtype=np.float32)):
        filtered, scale = env.filter(action)
        assert scale == 1.0 and filtered is action
    _, _, _, _, info = env.step(np.zeros(15, dtype=np.float32))
    assert info["safety_filter_scale"] == 1.0
    env.close()


def test_the_filter_only_shortens_and_keeps_every_gap_from_closing_too_fast(rng: np.random.Generator) -> None:
    env = SafetyFilter(gym.make("NewtonPF/PlanarReach-v1"))
    base = env.unwrapped
    acted = 0
    for seed in range(4):
        env.reset(seed=seed)
        for _ in range(25):
            action = rng.uniform(-1.0, 1.0, 15).astype(np.float32)
            filtered, scale = env.filter(action)
            assert 0.0 <= scale <= 1.0
            np.testing.assert_allclose(filtered, scale * action, rtol=1e-6, atol=1e-7)  # the same direction, not longer
            acted += scale < 1.0
            assert_within_the_damper_bound(base, filtered)
            _, _, terminated, truncated, _ = env.step(filtered)  # the filter's own step would do the same
            if terminated or truncated:
                break
    assert acted > 0, "no action needed filtering: the check above was empty"
    env.close()


def test_the_filter_keeps_random_actions_out_of_the_obstacles() -> None:
    crashes = {}
    for filtered in (False, True):
        env = gym.make("NewtonPF/PlanarReachTest2-v1")
        env = SafetyFilter(env) if filtered else env
        policy, crashes[filtered] = RandomPolicy(env, 0), 0
        for seed in range(4):
            observation, _ = env.reset(seed=seed)
            while True:
                observation, _, terminated, truncated, info = env.step(policy.predict(observation)[0])
                if terminated or truncated:
                    crashes[filtered] += int(info["collision"])
                    break
        env.close()
    assert crashes[False] >= 3 and crashes[True] == 0, crashes


def test_the_filter_checks_what_it_wraps() -> None:
    with pytest.raises(TypeError, match="SafetyFilter wraps a gym_newtonpf ReachEnv, got CartPoleEnv"):
        SafetyFilter(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="fraction"):
        SafetyFilter(gym.make("NewtonPF/PlanarReachTest2-v1"), fraction=0.0)
    with pytest.raises(ValueError, match=r"security_distance must be >= 0, got -0\.001"):
        SafetyFilter(gym.make("NewtonPF/PlanarReachTest2-v1"), security_distance=-0.001)
    env = SafetyFilter(gym.make("NewtonPF/PlanarReachTest2-v1"))
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(15, dtype=np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action entries must lie in \[-1, 1\]"):
        env.step(np.full(15, 2.0, dtype=np.float32))
    env.close()


def test_the_filter_leaves_out_a_joint_held_at_its_limit() -> None:
    from controllers.damper import compute_damper_scale

    env = SafetyFilter(gym.make("NewtonPF/PlanarReachTest2-v1"))
    start = np.zeros(15)
    start[14] = np.pi  # the last joint on its upper limit
    env.reset(seed=0, options={"start": start})
    base = env.unwrapped
    action = np.full(15, -1.0, dtype=np.float32)
    action[14] = 1.0  # pushes the held joint further, which it cannot go
    _, scale = env.filter(action)
    motion = action.astype(np.float64) * base.max_joint_step
    motion[14] = 0.0
    assert scale == compute_damper_scale(base.field, base.joint_angles, motion, DAMPER_FRACTION, SECURITY_DISTANCE)
    env.close()


def push_at_the_nearest_obstacle(base: Any) -> np.ndarray:
    """Full speed straight at the obstacle nearest to any link of ``base``'s arm: each joint's sign of its closing row."""
    gaps, rows = compute_gap_rows(base.field, base.joint_angles)
    return np.sign(rows[int(np.argmin(gaps))]).astype(np.float32)


def test_the_filter_holds_a_policy_that_keeps_pushing_at_its_security_distance() -> None:
    outcomes = {}
    for security in (0.0, SECURITY_DISTANCE):
        env = SafetyFilter(gym.make("NewtonPF/PlanarReach-v1"), security_distance=security)
        base = env.unwrapped
        env.reset(seed=900_003)
        for _ in range(120):
            _, _, terminated, _, info = env.step(push_at_the_nearest_obstacle(base))  # every tick
            if terminated:
                break
        outcomes[security] = (info["collision"], info["episode_min_clearance"])
        env.close()
    # Without a security distance the gap halves each tick until contact: a collision.
    assert outcomes[0.0][0]
    # With one the arm stops short of it.
    collided, closest = outcomes[SECURITY_DISTANCE]
    assert not collided and closest >= 0.5 * SECURITY_DISTANCE, outcomes


def test_the_intervention_penalty_takes_kappa_times_what_the_filter_removed() -> None:
    from controllers.damper import compute_gap_rows

    kappa = 0.002
    plain = SafetyFilter(gym.make("NewtonPF/PlanarReach-v1"))
    penalised = SafetyFilter(gym.make("NewtonPF/PlanarReach-v1"), intervention_penalty=kappa)
    plain.reset(seed=900_003)
    penalised.reset(seed=900_003)
    base = plain.unwrapped
    scales = []
    for tick in range(60):
        if tick % 2:
            action = np.zeros(15, dtype=np.float32)  # safe: no penalty
        else:  # full speed at the nearest obstacle: the filter acts, more and more
            gaps, rows = compute_gap_rows(base.field, base.joint_angles)
            action = np.sign(rows[int(np.argmin(gaps))]).astype(np.float32)
        _, reward, terminated, truncated, info = plain.step(action)
        _, penalised_reward, _, _, penalised_info = penalised.step(action)
        scale = info["safety_filter_scale"]
        assert penalised_info["safety_filter_scale"] == scale  # the penalty changes the reward, not the motion
        assert penalised_reward == pytest.approx(reward - kappa * (1.0 - scale), abs=1e-12)
        if scale == 1.0:
            assert penalised_reward == reward
        scales.append(scale)
        if terminated or truncated:
            break
    assert min(scales) < 0.5, "the filter barely acted: the check above was weak"
    plain.close()
    penalised.close()


def test_the_penalty_is_refused_where_a_penalised_episode_could_rank_below_a_crash() -> None:
    from gym_newtonpf.reach_env import ReachEnv
    from gym_newtonpf.reward import PROGRESS_BOUND, RewardParams
    from gym_newtonpf.safety_filter import penalty_slack

    # The slack is the smaller of the two inequalities' room (dense) and 1 (sparse).
    assert penalty_slack(RewardParams()) == pytest.approx(5.0 - 2.0 * (PROGRESS_BOUND + 0.1))
    assert penalty_slack(RewardParams(success_bonus=0.5)) == pytest.approx(0.5 - 0.2)  # the success limit binds
    assert penalty_slack(RewardParams(collision_penalty=4.5)) == pytest.approx(4.5 - 4.2)  # the crash limit binds
    assert penalty_slack(RewardParams(reward_type="sparse")) == 1.0
    env = gym.make("NewtonPF/PlanarReach-v1")  # horizon 300: the bound is 0.8 / 300
    with pytest.raises(ValueError, match=r"intervention_penalty must be < 0\.8 / 300 steps = 0\.00266667 .*got 0\.003"):
        SafetyFilter(env, intervention_penalty=0.003)
    with pytest.raises(ValueError, match=r"intervention_penalty must be < 1 / 300 steps .*got 0\.004"):
        SafetyFilter(gym.make("NewtonPF/PlanarReachSparse-v1"), intervention_penalty=0.004)
    with pytest.raises(ValueError, match=r"intervention_penalty must be >= 0, got -0\.001"):
        SafetyFilter(env, intervention_penalty=-0.001)
    with pytest.raises(ValueError, match="needs an env with a horizon"):
        SafetyFilter(ReachEnv(difficulty="easy"), intervention_penalty=0.001)
    assert SafetyFilter(env, intervention_penalty=0.0026).intervention_penalty == 0.0026
    env.close()


def test_her_relabelling_pays_the_penalty_as_the_step_did() -> None:
    from controllers.damper import compute_gap_rows

    env = SafetyFilter(gym.make("NewtonPF/PlanarReachSparse-v1"), intervention_penalty=0.003)
    env.reset(seed=900_003)
    base = env.unwrapped
    rewards, infos, goals = [], [], []
    for _ in range(30):
        gaps, rows = compute_gap_rows(base.field, base.joint_angles)
        observation, reward, terminated, truncated, info = env.step(np.sign(rows[int(np.argmin(gaps))]).astype(np.float32))
        rewards.append(reward)
        infos.append(info)
        goals.append(observation["achieved_goal"])
        if terminated or truncated:
            break
    assert min(info["safety_filter_scale"] for info in infos) < 0.5  # the filter acted: the penalty is not 0
    desired = np.tile(base.scene.goal, (len(infos), 1))
    # Found first through the wrappers, as SB3's HerReplayBuffer finds it, one transition or a batch.
    compute_reward = env.get_wrapper_attr("compute_reward")
    assert [compute_reward(g, d, i) for g, d, i in zip(goals, desired, infos, strict=True)] == rewards
    np.testing.assert_array_equal(compute_reward(np.array(goals), desired, np.array(infos)), rewards)
    with pytest.raises(ValueError, match=r"needs each step's info\['safety_filter_scale'\]"):
        compute_reward(goals[0], desired[0], {key: value for key, value in infos[0].items() if key != "safety_filter_scale"})
    env.close()


def test_the_projecting_filter_passes_a_safe_action_and_keeps_every_gap_from_closing_too_fast(
    rng: np.random.Generator,
) -> None:
    env = SafetyFilter(gym.make("NewtonPF/PlanarReach-v1"), mode="project")
    base = env.unwrapped
    env.reset(seed=0)
    action = np.full(15, 1e-3, dtype=np.float32)
    filtered, scale = env.filter(action)
    assert scale == 1.0 and filtered is action
    scaling = SafetyFilter(env.env)  # the same env, behind the scale
    turned = nearer = 0
    for seed in range(4):
        env.reset(seed=seed)
        for _ in range(25):
            action = rng.uniform(-1.0, 1.0, 15).astype(np.float32)
            filtered, scale = env.filter(action)
            assert np.all(np.abs(filtered) <= 1.0)
            turned += not np.allclose(filtered, scale * action, rtol=1e-6, atol=1e-7)
            gaps = base.field.compute_obstacle_distances(base.joint_angles) - base.potential_params.obstacles.rho0
            if np.min(gaps) > SECURITY_DISTANCE:
                # Beyond d_s both meet the same bounds, and the projection keeps at least as much of the action.
                scaled, _ = scaling.filter(action)
                change, scale_change = np.linalg.norm(filtered - action), np.linalg.norm(scaled - action)
                assert change <= scale_change + 1e-6
                nearer += change < scale_change - 1e-3
            assert_within_the_damper_bound(base, filtered)  # the same bound as the scale's
            _, _, terminated, truncated, info = env.step(action)
            np.testing.assert_allclose(info["safety_filter_change"], np.max(np.abs(filtered - action)), atol=1e-7)
            if terminated or truncated:
                break
    assert turned >= 10 and nearer >= 10, (turned, nearer)  # the projection was exercised, and kept more
    env.close()


def test_the_projecting_filter_lets_an_arm_pressed_at_its_security_distance_slide() -> None:
    env = SafetyFilter(gym.make("NewtonPF/PlanarReach-v1"))
    base = env.unwrapped
    env.reset(seed=900_003)
    for _ in range(120):  # until held at d_s
        env.step(push_at_the_nearest_obstacle(base))
    gaps, _ = compute_gap_rows(base.field, base.joint_angles)
    assert np.min(gaps) == pytest.approx(SECURITY_DISTANCE, abs=1e-4)
    push = push_at_the_nearest_obstacle(base)
    stopped, _ = env.filter(push)
    projecting = SafetyFilter(env.env, mode="project")
    slid, _ = projecting.filter(push)
    # Scaled, the push is all but stopped; projected, it keeps what does not close the gap.
    assert np.max(np.abs(stopped)) < 0.05 and np.max(np.abs(slid)) > 0.5, (stopped, slid)
    env.close()


def test_the_filter_refuses_an_unknown_mode_and_a_penalty_it_cannot_measure() -> None:
    with pytest.raises(ValueError, match=r"mode must be one of 'scale', 'project', got 'slide'"):
        SafetyFilter(gym.make("NewtonPF/PlanarReachTest2-v1"), mode="slide")
    with pytest.raises(ValueError, match=r"intervention_penalty 0\.001 works with mode 'scale' only"):
        SafetyFilter(gym.make("NewtonPF/PlanarReachTest2-v1"), mode="project", intervention_penalty=0.001)
