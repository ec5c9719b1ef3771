"""BarrierPolicy (agents/barrier_policy.py): the push away from each gap, its refusals, training, save and load."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from agents.barrier_policy import BarrierPolicy
from agents.imitation import ImitationConfig, ImitationSpec, train_imitation
from agents.loading import load_agent
from agents.seeds import VALIDATION_SEED
from agents.training import make_training_env

ENV_ID = "NewtonPF/PlanarReach-v1"
SMALL_NET = dict(net_arch=dict(pi=[32, 32], vf=[16]), log_std_init=-2.0)


def new_model(env: object) -> object:
    from stable_baselines3 import PPO

    return PPO(BarrierPolicy, env, policy_kwargs=SMALL_NET, seed=0, device="cpu", n_steps=64, batch_size=32)


def observed_near_obstacles(env: object) -> dict[str, torch.Tensor]:
    """A validation state with at least two links in range of an obstacle, as a batch of one (torch)."""
    for seed in range(VALIDATION_SEED, VALIDATION_SEED + 50):
        observation, _ = env.reset(seed=seed)  # type: ignore[attr-defined]
        rows = observation["gap_rows"].reshape(15, 15)
        if (np.linalg.norm(rows, axis=1) > 1e-3).sum() >= 2:
            return {key: torch.as_tensor(value)[None] for key, value in observation.items()}
    raise AssertionError("no validation start within range of an obstacle")


def test_the_push_turns_the_mean_action_away_from_each_gap_and_vanishes_without_obstacles() -> None:
    env = make_training_env(ENV_ID, {"gap_rows": True}, None, False)
    policy = new_model(env).policy  # type: ignore[attr-defined]
    observation = observed_near_obstacles(env)
    rows = observation["gap_rows"].reshape(15, 15)
    with torch.no_grad():
        latent = policy.mlp_extractor.forward_actor(policy.extract_features(observation))
        head = policy.action_net(latent)
        # Alone, each link's term lowers that link's closing, by its strength times its row's norm [m].
        for link in np.flatnonzero(np.linalg.norm(rows.numpy(), axis=1) > 1e-3):
            policy.push_net.bias.fill_(-40.0)  # softplus(-40) = 4e-18: off (the weights start at zero)
            policy.push_net.bias[link] = 0.0  # softplus(0) = log 2
            alone = policy.get_distribution(observation).distribution.mean[0]
            lowered = float((head[0] - alone) @ rows[link])
            assert lowered == pytest.approx(np.log(2.0) * float(torch.linalg.vector_norm(rows[link])), rel=1e-4)
        torch.manual_seed(0)
        torch.nn.init.normal_(policy.push_net.weight, std=0.1)  # a state-dependent push
        mean = policy.get_distribution(observation).distribution.mean
        strength = torch.nn.functional.softplus(policy.push_net(latent))[0]
        # Together they are the difference between the mean and the action head's output.
        norms = torch.clamp(torch.linalg.vector_norm(rows, dim=1, keepdim=True), min=1e-6)
        torch.testing.assert_close(head[0] - mean[0], strength @ (rows / norms))
        assert float(torch.linalg.vector_norm(head - mean)) > 1e-4
        # No obstacle in range: zero rows, no push, the mean is the action head's.
        far = {**observation, "gap_rows": torch.zeros_like(observation["gap_rows"])}
        latent_far = policy.mlp_extractor.forward_actor(policy.extract_features(far))
        torch.testing.assert_close(policy.get_distribution(far).distribution.mean, policy.action_net(latent_far))
        # forward, evaluate_actions and predict agree with get_distribution's mean.
        actions, _, log_prob = policy(observation, deterministic=True)
        torch.testing.assert_close(actions, mean)
        predicted, _ = policy.predict({key: value.numpy() for key, value in observation.items()}, deterministic=True)
        np.testing.assert_allclose(predicted, np.clip(mean.numpy(), -1.0, 1.0), rtol=1e-6, atol=1e-7)
        _, evaluated, _ = policy.evaluate_actions(observation, actions)
        torch.testing.assert_close(evaluated, log_prob)
    env.close()


def test_the_push_heads_get_the_damper_losss_gradient() -> None:
    env = make_training_env(ENV_ID, {"gap_rows": True}, None, False)
    policy = new_model(env).policy  # type: ignore[attr-defined]
    observation = observed_near_obstacles(env)
    rows = observation["gap_rows"].reshape(1, 15, 15)
    in_range = np.flatnonzero(np.linalg.norm(rows[0].numpy(), axis=1) > 1e-3)
    for link in range(15):
        policy.zero_grad()
        mean = policy.get_distribution(observation).distribution.mean
        # Link i's closing r_i . mean: its own push bias lowers it at the rate softplus'(b_i) |r_i|.
        closing = rows[0, link] @ mean[0]
        closing.backward()
        gradient = policy.push_net.bias.grad.numpy()
        if link in in_range:
            expected = -torch.sigmoid(policy.push_net.bias[link]).item() * float(torch.linalg.vector_norm(rows[0, link]))
            assert gradient[link] == pytest.approx(expected, rel=1e-4)
        else:
            assert gradient[link] == 0.0  # no obstacle in range: no push, no gradient
    env.close()


def test_the_barrier_policy_refuses_an_observation_without_gap_rows() -> None:
    env = make_training_env(ENV_ID, {}, None, False)
    with pytest.raises(ValueError, match=r"BarrierPolicy needs a gap_rows observation of shape \(225,\) .*got None"):
        new_model(env)
    env.close()
    with pytest.raises(ValueError, match=r"policy must be one of MultiInputPolicy, BarrierPolicy, got 'CnnPolicy'"):
        ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "policy": "CnnPolicy"}, "bc")
    # Refused by the config already, before a run folder is made.
    with pytest.raises(
        ValueError, match=r"policy BarrierPolicy reads the gap_rows observation: env_kwargs must set gap_rows: true, got None"
    ):
        ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "policy": "BarrierPolicy"}, "bc")


def test_smoke_dagger_trains_a_barrier_policy_that_ppo_saves_loads_and_fine_tunes(tmp_path: Path) -> None:
    config = tmp_path / "dagger.yml"
    entry = {
        "policy": "BarrierPolicy",
        "policy_kwargs": "dict(net_arch=dict(pi=[32, 32], vf=[16]), log_std_init=-2.0)",
        "n_timesteps": 700,
        "demo_timesteps": 500,
        "round_timesteps": 200,
        "epochs": 2,
        "expert_lookahead": 0,
        "safety_weight": 100,
        "safety_loss": "hinge",
        "env_kwargs": {"gap_rows": True},
    }
    config.write_text(yaml.safe_dump({ENV_ID: entry}))
    train_imitation(ImitationSpec("dagger", ENV_ID, 0, tmp_path / "run", config=config, eval_episodes=1), progress=False)
    env = make_training_env(ENV_ID, {"gap_rows": True}, None, False)
    name, model = load_agent(str(tmp_path / "run" / "model.zip"), env)
    assert name == "ppo" and isinstance(model.policy, BarrierPolicy)
    observation, _ = env.reset(seed=VALIDATION_SEED)
    before, _ = model.predict(observation, deterministic=True)
    model.save(tmp_path / "again.zip")
    _, again = load_agent(str(tmp_path / "again.zip"), env)
    np.testing.assert_array_equal(again.predict(observation, deterministic=True)[0], before)
    weights = model.policy.push_net.weight.detach().clone()
    model.learn(64)  # PPO trains it as it is, the push head included
    assert not torch.equal(model.policy.push_net.weight.detach(), weights)
    assert model.predict(observation, deterministic=True)[0].shape == (15,)
    env.close()
