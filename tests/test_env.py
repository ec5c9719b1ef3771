"""The Gymnasium environments: API conformance, determinism, PyBullet against controllers, errors."""

from __future__ import annotations

import pickle
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import gym_newtonpf
from controllers import forward_kinematics
from gym_newtonpf import ENV_IDS, ReachEnv
from gym_newtonpf.urdf import MIN_COLLISION_RADIUS


def rollout(env: gym.Env, seed: int, steps: int) -> list[tuple[object, ...]]:
    """Observations, rewards, flags and infos of a seeded rollout of seeded random actions."""
    env.action_space.seed(seed)
    observation, info = env.reset(seed=seed)
    trace: list[tuple[object, ...]] = [(observation, info)]
    for _ in range(steps):
        observation, reward, terminated, truncated, info = env.step(0.3 * env.action_space.sample())
        trace.append((observation, reward, terminated, truncated, info))
        if terminated or truncated:
            observation, info = env.reset()
            trace.append((observation, info))
    return trace


def assert_same(a: object, b: object) -> None:
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys()
        for key in a:
            assert_same(a[key], b[key])
    elif isinstance(a, tuple | list):
        assert isinstance(b, tuple | list) and len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_same(x, y)
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b)
    else:
        assert a == b or (isinstance(a, float) and np.isnan(a) and np.isnan(b))


def test_every_id_is_registered_once() -> None:
    assert len(ENV_IDS) == len(set(ENV_IDS)) >= 3
    assert {"NewtonPF/PlanarReach-v1", "NewtonPF/PlanarReachTest1-v1", "NewtonPF/PlanarReachTest2-v1"} <= set(ENV_IDS)
    for env_id in ENV_IDS:
        assert gym.spec(env_id).max_episode_steps == gym_newtonpf.MAX_EPISODE_STEPS


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_gymnasium_and_sb3_checkers_pass_without_warnings(env_id: str) -> None:
    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        # The render check would open PyBullet's GUI for render_mode="human"; rgb_array is checked below.
        check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=True)
    env.close()
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_seeded_rollouts_repeat_exactly_and_stay_in_the_spaces(env_id: str) -> None:
    first, second = gym.make(env_id), gym.make(env_id)
    a, b = rollout(first, seed=7, steps=40), rollout(second, seed=7, steps=40)
    assert_same(a, b)
    for entry in a:
        assert first.observation_space.contains(entry[0])
    first.close(), second.close()
    first.close()  # closing twice does nothing


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_env_survives_pickling(env_id: str) -> None:
    env = gym.make(env_id)
    clone = pickle.loads(pickle.dumps(env.unwrapped))
    assert_same(rollout(env.unwrapped, seed=3, steps=15), rollout(clone, seed=3, steps=15))
    env.close(), clone.close()


def test_random_scenes_differ_between_seeds_and_are_valid() -> None:
    env = gym.make("NewtonPF/PlanarReach-v1").unwrapped
    goals = []
    for seed in range(5):
        _, info = env.reset(seed=seed)
        scene = env.scene
        goals.append(scene.goal)
        assert len(scene.obstacles) == 10
        assert info["min_clearance"] > 0.0  # the start is clear of every forbidden zone
        assert all(np.linalg.norm(o.center - scene.goal) - o.radius >= 0.05 for o in scene.obstacles)
        assert np.linalg.norm(scene.goal) <= 0.9 * 3.0
    assert len({tuple(g) for g in goals}) == 5
    env.close()


def test_pybullet_links_match_controllers_kinematics(rng: np.random.Generator) -> None:
    env = gym.make("NewtonPF/PlanarReach-v1").unwrapped
    env.reset(seed=0)
    for _ in range(5):
        q = rng.uniform(-1.5, 1.5, env.chain.n_joints)
        env._sim.reset_joint_angles(q)
        frames = env._sim.get_link_frame_positions()
        pose = forward_kinematics(env.chain, env._sim.get_joint_angles())
        np.testing.assert_allclose(frames[:-1], pose.joint_origins, atol=1e-6)  # PyBullet keeps link frames in float32
        np.testing.assert_allclose(frames[-1], pose.ee_position, atol=1e-6)
    env.close()


@pytest.mark.parametrize("link_radius", [0.0, 0.01])
def test_pybullet_closest_points_match_controllers_distances(rng: np.random.Generator, link_radius: float) -> None:
    env = gym.make("NewtonPF/PlanarReachTest2-v1", link_radius=link_radius).unwrapped
    env.reset(seed=0)
    # A zero-radius link is a capsule of MIN_COLLISION_RADIUS to PyBullet.
    pybullet_radius = max(link_radius, MIN_COLLISION_RADIUS)
    errors = []
    for _ in range(4):
        q = rng.uniform(-0.6, 0.6, env.chain.n_joints)
        env._sim.reset_joint_angles(q)
        distances = env.field.compute_obstacle_distances(q)
        for link in range(env.chain.n_joints):
            for index, name in enumerate(env._obstacle_names):
                theirs, _, _ = env._sim.get_closest_points("arm", name, link)
                if distances[link, index] < 0.0 or theirs > 5.0:
                    continue
                errors.append(abs(theirs + (pybullet_radius - link_radius) - distances[link, index]))
    assert len(errors) > 100
    # Bullet's GJK is exact in the typical case (a systematic error would move the median) and stops a few
    # queries early, near contact, by some 1e-5 m: agreement to 0.1 mm, a hundredth of rho0.
    assert np.median(errors) < 1e-9
    assert max(errors) < 1e-4
    env.close()


def test_observation_layout() -> None:
    env = gym.make("NewtonPF/PlanarReachTest2-v1").unwrapped
    observation, info = env.reset(seed=0)
    n = env.chain.n_joints
    action = np.linspace(-1.0, 1.0, n).astype(np.float32)
    observation, _, _, _, info = env.step(action)
    vector = observation["observation"]
    q = env._sim.get_joint_angles()
    np.testing.assert_allclose(vector[:n], q, atol=1e-6)
    np.testing.assert_allclose(vector[n : 2 * n], action * env.max_joint_step, atol=1e-6)  # tracked to 1e-8 rad
    pose = forward_kinematics(env.chain, q)
    np.testing.assert_allclose(vector[2 * n : 2 * n + 3], pose.ee_position, atol=1e-6)
    np.testing.assert_allclose(observation["achieved_goal"], pose.ee_position, atol=1e-6)
    np.testing.assert_allclose(observation["desired_goal"], [0.4, 1.1, 0.0], atol=1e-6)
    clearance = env.field.compute_obstacle_distances(q).min(axis=1) - env.potential_params.obstacles.rho0
    np.testing.assert_allclose(vector[2 * n + 3 : 3 * n + 3], np.minimum(clearance, env.sensing_range), atol=1e-6)
    offsets = vector[3 * n + 3 :].reshape(n, 3)
    near = clearance <= env.sensing_range
    distance = clearance + env.potential_params.obstacles.rho0
    np.testing.assert_allclose(np.linalg.norm(offsets[near], axis=1), np.abs(distance[near]), atol=1e-6)
    assert np.all(offsets[~near] == 0.0)
    assert info["min_clearance"] == pytest.approx(clearance.min())
    env.close()


def test_collision_terminates_and_is_penalised() -> None:
    env = gym.make("NewtonPF/PlanarReachTest2-v1").unwrapped
    env.reset(seed=0)
    # Swing the whole arm clockwise into obstacles 8 and 9 beside the upright start.
    for _ in range(20):
        _, reward, terminated, truncated, info = env.step(-np.ones(env.chain.n_joints, dtype=np.float32))
        if terminated:
            break
    assert terminated and info["collision"] and not info["is_success"] and not truncated
    assert reward < -env.reward_params.collision_penalty + 2.0 * env.reward_params.clearance_weight
    assert info["cost"] == 1.0
    env.close()


def test_compute_reward_is_batched_and_matches_the_step_reward() -> None:
    for reward_type in ("dense", "sparse"):
        env = gym.make("NewtonPF/PlanarReachTest2-v1", reward_type=reward_type).unwrapped
        observation, _ = env.reset(seed=0)
        achieved, desired, infos, rewards = [], [], [], []
        for k in range(6):
            observation, reward, _, _, info = env.step(np.full(env.chain.n_joints, 0.2 * (-1) ** k, dtype=np.float32))
            achieved.append(observation["achieved_goal"])
            desired.append(observation["desired_goal"])
            infos.append(info)
            rewards.append(reward)
        batch = env.compute_reward(np.array(achieved), np.array(desired), np.array(infos))
        assert batch.shape == (6,)
        np.testing.assert_allclose(batch, rewards, rtol=0, atol=0)
        if reward_type == "sparse":
            assert set(np.unique(batch)) <= {-1.0, 0.0, 1.0}
        # HER relabels goals: achieving the goal gives the best reward of its type.
        relabelled = env.compute_reward(np.array(achieved), np.array(achieved), np.array(infos))
        assert np.all(relabelled >= batch)
        env.close()


def test_rgb_array_rendering_frames_the_scene() -> None:
    env = gym.make("NewtonPF/PlanarReachTest2-v1", render_mode="rgb_array", render_width=160, render_height=120)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3  # not a blank picture
    assert env.metadata["render_fps"] == 60
    assert ReachEnv.metadata["render_fps"] == 60  # the class-level dict is never written
    env.close()


def test_the_camera_projects_the_goal_where_pybullet_draws_it() -> None:
    env = gym.make("NewtonPF/PlanarReachTest2-v1", render_mode="rgb_array").unwrapped
    env.reset(seed=0)
    raw = env._sim.render(env._camera)  # PyBullet's own picture, before our drawing
    r, g, b = (raw[..., k].astype(int) for k in range(3))
    rows, columns = np.nonzero((g > 120) & (g - r > 60) & (g - b > 60))  # the green goal sphere
    assert len(rows) >= 4
    (column, row), edge = env._camera.project(np.stack([env.scene.goal, env.scene.goal + np.array([0.02, 0.0, 0.0])]))
    # Pixel i covers [i, i + 1); within a pixel, the renderer's and our conventions may differ.
    assert abs(columns.mean() + 0.5 - column) < 1.0 and abs(rows.mean() + 0.5 - row) < 1.0
    # The sphere is the tolerance's size: its pixels span about the projected diameter.
    assert abs((columns.max() - columns.min() + 1) - 2 * np.linalg.norm(edge - (column, row))) <= 2.0
    drawn = env.render()
    assert np.any(drawn != raw)  # the circle and crosshair on top
    env.close()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"scene": "test3"}, "scene must be one of"),
        ({"difficulty": "extreme"}, "difficulty must be one of"),
        ({"reward_type": "shaped"}, "reward_type must be one of"),
        ({"n_links": 0}, "n_links must be an integer >= 1, got 0"),
        ({"max_joint_step": 0.0}, "max_joint_step must be > 0, got 0.0"),
        ({"n_obstacles": -1}, "n_obstacles must be an integer >= 0 or None"),
        ({"render_mode": "ascii"}, "render_mode must be one of"),
        ({"link_radius": -0.1}, "link_radius must be >= 0"),
    ],
)
def test_bad_kwargs_raise(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ReachEnv(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "action, message",
    [
        (np.zeros(14, dtype=np.float32), r"action must have shape \(15,\), got shape \(14,\)"),
        (np.full(15, np.nan, dtype=np.float32), "action must be finite, got nan at index 0"),
        (np.r_[np.zeros(14), 1.5].astype(np.float32), r"action entries must lie in \[-1, 1\], got 1.5 at index 14"),
    ],
)
def test_bad_actions_raise(action: np.ndarray, message: str) -> None:
    env = gym.make("NewtonPF/PlanarReachTest2-v1").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)
    env.close()


def test_reset_options_override_the_start_and_reject_bad_ones() -> None:
    env = gym.make("NewtonPF/PlanarReachTest2-v1").unwrapped
    start = np.r_[0.005, np.zeros(14)]  # tilted a little towards obstacle 8, still clear
    observation, _ = env.reset(seed=0, options={"start": start})
    np.testing.assert_allclose(observation["observation"][:15], start, atol=1e-6)
    with pytest.raises(ValueError, match="options may contain 'scene' and 'start'"):
        env.reset(options={"goal": [0, 0, 0]})
    with pytest.raises(ValueError, match="inside a forbidden zone"):
        env.reset(options={"start": np.r_[-0.06, np.zeros(14)]})  # swings link 7 into obstacle 8
    env.close()


def test_start_problem_says_what_reset_would_raise() -> None:
    env = gym.make("NewtonPF/PlanarReachTest2-v1").unwrapped
    with pytest.raises(RuntimeError, match="call reset"):
        env.start_problem(np.zeros(15))
    env.reset(seed=0)
    clear = np.r_[0.005, np.zeros(14)]
    assert env.start_problem(clear) is None
    in_zone = np.r_[-0.06, np.zeros(14)]  # swings link 7 into obstacle 8
    bad_starts = {
        "inside a forbidden zone": in_zone,
        "start[0] = 1e+09 rad is outside joint 0's limits": np.full(15, 1e9),
        "start[14] = 1e+09 rad is outside joint 14's limits": np.r_[in_zone[:14], 1e9],  # limits before the zone
        "the start must have shape (15,), got (14,)": np.zeros(14),
        "start must be finite, got nan at index 0": np.r_[np.nan, np.zeros(14)],
        "start must be finite, got inf at index 3": np.r_[np.zeros(3), np.inf, np.zeros(11)],
        "start must have shape (any,), got shape (15, 1)": np.zeros((15, 1)),
    }
    for expected, start in bad_starts.items():
        problem = env.start_problem(start)
        assert problem is not None and expected in problem
        with pytest.raises(ValueError) as raised:
            env.reset(options={"scene": env.scene, "start": start})
        assert str(raised.value) == problem
    env.close()


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_runs_two_workers(mode: str) -> None:
    envs = gym.make_vec("NewtonPF/PlanarReach-v1", num_envs=2, vectorization_mode=mode)
    observations, _ = envs.reset(seed=[0, 1])
    assert observations["observation"].shape == (2, 93)
    assert not np.array_equal(observations["desired_goal"][0], observations["desired_goal"][1])
    for _ in range(5):
        observations, rewards, _, _, infos = envs.step(0.2 * envs.action_space.sample())
        assert rewards.shape == (2,) and "is_success" in infos
    envs.close()


def test_step_before_reset_raises() -> None:
    env = gym.make("NewtonPF/PlanarReach-v1").unwrapped
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(15, dtype=np.float32))
    env.close()


def test_longest_arm_pybullet_can_hold_is_accepted_and_one_more_link_is_refused() -> None:
    from gym_newtonpf.reach_env import MAX_LINKS

    env = ReachEnv(n_links=MAX_LINKS, scene="test2")
    env.reset(seed=0)
    env.step(np.zeros(MAX_LINKS, dtype=np.float32))
    env.close()
    with pytest.raises(ValueError, match=rf"n_links must be an integer in \[1, {MAX_LINKS}\], got {MAX_LINKS + 1}"):
        ReachEnv(n_links=MAX_LINKS + 1, scene="test2")


def test_the_link_limit_is_pybullets_own() -> None:
    # One link past MAX_LINKS, loaded straight into PyBullet, fails its joint-state query: the check is not too strict.
    import pybullet

    from controllers.chain import planar_arm
    from gym_newtonpf.reach_env import MAX_LINKS
    from gym_newtonpf.simulation import BulletSim

    sim = BulletSim(1.0 / 120.0)
    sim.load_arm(planar_arm(MAX_LINKS + 1, 0.2, 0.01))
    with pytest.raises(pybullet.error, match="getJointState failed"):
        sim.get_joint_angles()
    sim.close()


def test_an_arm_too_short_for_its_scenes_is_refused_at_construction() -> None:
    with pytest.raises(ValueError, match=r"the arm is too short for 'medium' scenes: n_links=1 \(reach 0.2 m\)"):
        ReachEnv(n_links=1)


def test_n_obstacles_is_refused_with_a_paper_scene() -> None:
    with pytest.raises(ValueError, match="n_obstacles applies to random scenes only; scene 'test1' has its own obstacles, got 4"):
        ReachEnv(scene="test1", n_obstacles=4)


def test_a_closed_env_says_so() -> None:
    env = ReachEnv(scene="test2", render_mode="rgb_array")
    env.reset(seed=0)
    env.close()
    for call in (lambda: env.step(np.zeros(15, dtype=np.float32)), lambda: env.reset(seed=0), env.render):
        with pytest.raises(RuntimeError, match="this env is closed"):
            call()


def test_starts_outside_the_joint_limits_and_goals_out_of_reach_are_refused() -> None:
    env = ReachEnv(scene="test2")
    with pytest.raises(ValueError, match=r"start\[0\] = 1e\+09 rad is outside joint 0's limits \[-3.14159, 3.14159\] rad"):
        env.reset(seed=0, options={"start": np.full(15, 1e9)})
    env.reset(seed=0, options={"start": np.r_[np.zeros(14), np.pi]})  # on the limit is inside
    far = gym_newtonpf.Scene("far", np.array([0.0, 3.5, 0.0]), env.scene.obstacles, np.zeros(15))
    with pytest.raises(ValueError, match=r"is 3.5 m from the base, beyond the arm's reach of 3 m"):
        env.reset(options={"scene": far})
    env.close()


def test_a_joint_held_on_its_limit_leaves_the_rest_of_the_arm_moving_as_commanded() -> None:
    # A policy that reads q in float32 (pi is 8.7e-8 rad off there) nudges a joint held on its limit past it every
    # other tick. PyBullet's own joint-limit constraint, reached, then moved the other joints by up to 0.02 rad more
    # than commanded (README, "More training scenes"); the env stops the joint on the chain's limit itself, short of
    # PyBullet's (gym_newtonpf.urdf.PYBULLET_LIMIT_MARGIN).
    env = ReachEnv(n_obstacles=0)
    start = np.zeros(15)
    start[11] = np.pi
    env.reset(seed=0, options={"start": start})
    rng = np.random.default_rng(0)
    for tick in range(300):
        command = rng.uniform(-1.0, 1.0, 15).astype(np.float32)
        command[11] = (1.5e-7 if tick % 2 == 0 else -8.7e-8) / env.max_joint_step
        previous = env.joint_angles
        expected = env.chain.stop_at_limits(previous, command.astype(np.float64) * env.max_joint_step)
        env.step(command)
        np.testing.assert_allclose(env.last_joint_step, expected, rtol=0, atol=1e-9, err_msg=f"tick {tick}")
        assert env.joint_angles[11] <= np.pi + 1e-9
    env.close()


def test_an_env_dropped_without_close_leaves_no_folder_and_no_warning(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import gc
    import tempfile

    # A temporary folder of this test's own: another process's env (a parallel test worker, a training run) makes
    # and removes its URDF folder in the shared one at any moment, which made a comparison there flaky.
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))

    def ours() -> set[Path]:
        return set(Path(tempfile.gettempdir()).glob("gym_newtonpf_*"))

    before = ours()
    assert before == set()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = ReachEnv(scene="test2")
        env.reset(seed=0)
        assert ours() == before  # the URDF's folder is gone once PyBullet has read it
        del env
        gc.collect()
    assert [str(w.message) for w in caught if "cleaning up" in str(w.message) or issubclass(w.category, ResourceWarning)] == []
