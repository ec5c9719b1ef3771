"""The proximity features extractor (agents/proximity_features.py): its formulas, its refusals, a DAgger run on it."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml

import gym_newtonpf  # noqa: F401  (registers the envs)
from agents.imitation import Dataset, ImitationSpec, train_imitation
from agents.loading import load_agent
from agents.proximity_features import PROXIMITY_SCALES, ProximityExtractor
from agents.seeds import VALIDATION_SEED
from agents.training import make_training_env

N = 15
#: The entries the extractor appends, counted from its docstring rather than read from it: 2 per scale and link, and
#: one reach per link.
EXTRA = N * (2 * len(PROXIMITY_SCALES) + 1)


def reference_features(observation: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """The module docstring's e, p and z for one observation, in numpy, one link and one scale at a time."""
    clearance = np.maximum(observation[2 * N + 3 : 3 * N + 3], 0.0)
    rows = rows.reshape(N, N)
    nearness = np.array([[np.exp(-clearance[i] / s) for s in PROXIMITY_SCALES] for i in range(N)])
    pushes = np.zeros((len(PROXIMITY_SCALES), N))
    reach = np.zeros(N)
    for i in range(N):
        norm = np.linalg.norm(rows[i])
        if norm > 0:
            for k in range(len(PROXIMITY_SCALES)):
                pushes[k] += nearness[i, k] * rows[i] / norm
            reach[i] = norm / (norm + clearance[i])
    return np.concatenate([nearness.ravel(), pushes.ravel(), reach])


def visited_observations(count: int) -> list[dict[str, np.ndarray]]:
    env = gym.make("NewtonPF/PlanarReach-v1", gap_rows=True)
    observation, _ = env.reset(seed=VALIDATION_SEED)
    generator = np.random.default_rng(0)
    seen = [observation]
    while len(seen) < count:
        observation, _, terminated, truncated, _ = env.step(generator.uniform(-1, 1, N).astype(np.float32))
        seen.append(observation)
        if terminated or truncated:
            observation, _ = env.reset(seed=VALIDATION_SEED + len(seen))
    env.close()
    return seen


def test_the_appended_features_are_the_docstrings_formulas_on_visited_states() -> None:
    observations = visited_observations(40)
    extractor = ProximityExtractor(gym.make("NewtonPF/PlanarReach-v1", gap_rows=True).observation_space)
    batch = {key: torch.tensor(np.stack([o[key] for o in observations])) for key in observations[0]}
    features = extractor(batch).detach().numpy()  # statistics unset: the identity
    assert features.shape == (40, extractor.features_dim)
    flat = np.concatenate([batch[key].numpy().reshape(40, -1) for key in sorted(batch)], axis=1)
    np.testing.assert_array_equal(features[:, :-EXTRA], flat)
    expected = np.stack([reference_features(o["observation"], o["gap_rows"]) for o in observations])
    np.testing.assert_allclose(features[:, -EXTRA:], expected, rtol=1e-5, atol=1e-6)
    # The walk comes near obstacles: some link is within the smallest scale, so the test sees the sharp end.
    assert expected[:, : N * len(PROXIMITY_SCALES)].max() > np.exp(-1.0)


def test_a_zero_row_adds_no_push_and_a_touching_link_is_fully_near() -> None:
    space = gym.make("NewtonPF/PlanarReach-v1", gap_rows=True).observation_space
    extractor = ProximityExtractor(space)
    observation = np.zeros((1, 6 * N + 3), np.float32)
    observation[0, 2 * N + 3 : 3 * N + 3] = 0.5
    observation[0, 2 * N + 3 + 2] = 0.0  # link 2 touches its obstacle
    observation[0, 2 * N + 3 + 4] = -0.01  # link 4 is inside one: counted as touching
    rows = np.zeros((1, N, N), np.float32)
    rows[0, 2, 0] = 0.003
    rows[0, 4, 1] = -0.004
    batch = {
        "observation": torch.tensor(observation),
        "gap_rows": torch.tensor(rows.reshape(1, -1)),
        "achieved_goal": torch.zeros(1, 3),
        "desired_goal": torch.zeros(1, 3),
    }
    scales = len(PROXIMITY_SCALES)
    extra = extractor(batch)[0, -EXTRA:].detach().numpy()
    nearness = extra[: N * scales].reshape(N, scales)
    pushes = extra[N * scales : 2 * N * scales].reshape(scales, N)
    reach = extra[2 * N * scales :]
    np.testing.assert_allclose(nearness[[2, 4]], 1.0)
    np.testing.assert_allclose(nearness[0], np.exp(-0.5 / np.array(PROXIMITY_SCALES)), rtol=1e-6, atol=1e-12)
    # Only the two links with rows push, each along its unit row: joints 0 (+1) and 1 (-1), on every scale.
    expected = np.zeros((scales, N))
    expected[:, 0], expected[:, 1] = 1.0, -1.0
    np.testing.assert_allclose(pushes, expected, atol=1e-6)
    np.testing.assert_allclose(reach[[2, 4]], 1.0)
    assert np.all(reach[[i for i in range(N) if i not in (2, 4)]] == 0.0)


def test_the_extractor_refuses_a_space_without_gap_rows_or_of_sizes_no_arm_has() -> None:
    plain = gym.make("NewtonPF/PlanarReach-v1").observation_space
    with pytest.raises(ValueError, match=r"gap_rows=True.*achieved_goal"):
        ProximityExtractor(plain)
    box = gym.spaces.Box(-1, 1, (N * N,), np.float32)
    odd = gym.spaces.Dict({"observation": gym.spaces.Box(-1, 1, (6 * N + 4,), np.float32), "gap_rows": box})
    with pytest.raises(ValueError, match=rf"got {6 * N + 4} and {N * N}"):
        ProximityExtractor(odd)
    short = gym.spaces.Dict({"observation": gym.spaces.Box(-1, 1, (6 * N + 3,), np.float32), "gap_rows": box})
    ProximityExtractor(short)  # the sizes of one arm: accepted
    rows = gym.spaces.Box(-1, 1, (N * N - 1,), np.float32)
    wrong = gym.spaces.Dict({"observation": gym.spaces.Box(-1, 1, (6 * N + 3,), np.float32), "gap_rows": rows})
    with pytest.raises(ValueError, match=rf"got {6 * N + 3} and {N * N - 1}"):
        ProximityExtractor(wrong)


def test_smoke_dagger_on_the_proximity_extractor_standardises_its_features_and_saves_and_loads(tmp_path: Path) -> None:
    env_id = "NewtonPF/PlanarReachEasy-v1"
    net = "dict(features_extractor_class=ProximityExtractor, net_arch=dict(pi=[16], vf=[16]), log_std_init=-2.0)"
    entry = {
        "policy": "MultiInputPolicy",
        "policy_kwargs": net,
        "expert_lookahead": 0,
        "n_timesteps": 700,
        "demo_timesteps": 400,
        "round_timesteps": 200,
        "epochs": 1,
        "env_kwargs": {"gap_rows": True},
    }
    config = tmp_path / "dagger.yml"
    config.write_text(yaml.safe_dump({env_id: entry}))
    out = tmp_path / "run"
    train_imitation(ImitationSpec("dagger", env_id, 0, out, config=config, eval_episodes=1), progress=False)
    assert len(json.loads((out / "metrics.json").read_text())) >= 2
    env = make_training_env(env_id, {"gap_rows": True}, None, False)
    _, model = load_agent(str(out / "model.zip"), env)
    extractor = model.policy.features_extractor
    assert isinstance(extractor, ProximityExtractor)
    # The statistics come from the first round's data and cover the appended features too.
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    observations, _ = Dataset.load(out / "checkpoint" / "dataset.npz", state["pairs"]).arrays()
    with torch.no_grad():
        flat = extractor.flatten({key: torch.tensor(value) for key, value in observations.items()})
    assert extractor.mean.shape == (extractor.features_dim,) == (flat.shape[1],)
    assert float(extractor.std[-EXTRA:].sub(1.0).abs().max()) > 0.0  # set, not left at the identity
    observation, _ = env.reset(seed=VALIDATION_SEED)
    action, _ = model.predict(observation, deterministic=True)
    assert action.shape == (N,) and np.all(np.isfinite(action))
    env.close()
