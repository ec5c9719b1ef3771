"""Ensembles of imitation learners (agents/ensemble.py): the mean action, the one-zip file, and training one."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import yaml

import agents.loading
from agents.ensemble import EnsemblePolicy, ensemble_document, is_ensemble, load_ensemble, save_ensemble
from agents.evaluation import evaluate
from agents.imitation import ImitationConfig, ImitationSpec, train_imitation
from agents.loading import infer_algorithm, load_agent
from agents.pretrained import package_agent
from agents.seeds import TEST_SEED, VALIDATION_SEED
from agents.training import make_training_env

ENV_ID = "NewtonPF/PlanarReachEasy-v1"
TINY_DAGGER = {
    "policy": "MultiInputPolicy",
    "n_timesteps": 700,
    "demo_timesteps": 400,
    "round_timesteps": 300,
    "epochs": 2,
    "policy_kwargs": "dict(net_arch=dict(pi=[16], vf=[16]), log_std_init=-2.0)",
    "expert_lookahead": 0,
}


class FixedAction:
    """A member that acts one action (or one batch of actions) whatever it sees."""

    def __init__(self, action: list[float] | list[list[float]]) -> None:
        self.action = np.array(action, dtype=np.float32)

    def predict(self, observation: Any, deterministic: bool = True) -> tuple[np.ndarray, None]:
        return self.action, None


def test_the_ensemble_acts_its_members_clipped_mean_slowed_by_their_spread() -> None:
    members = [FixedAction([0.2, 1.6]), FixedAction([0.6, -0.4])]  # 1.6 is clipped to 1, as the env would
    mean = np.array([0.4, 0.3])
    action, state = EnsemblePolicy(members).predict({"observation": np.zeros(3)})
    assert state is None and action.dtype == np.float32
    np.testing.assert_allclose(action, mean, rtol=1e-6)
    spread = np.sqrt(np.mean((np.array([[0.2, 1.0], [0.6, -0.4]]) - mean) ** 2))
    np.testing.assert_allclose(EnsemblePolicy(members, 2.0).predict(None)[0], mean / (1 + 2 * spread), rtol=1e-6)
    np.testing.assert_allclose(EnsemblePolicy(members[:1]).predict(None)[0], [0.2, 1.0], rtol=1e-6)
    # A batch: each observation is slowed by its own members' spread, not the batch's.
    batch = EnsemblePolicy([FixedAction([[0.2, 1.6], [0.5, 0.5]]), FixedAction([[0.6, -0.4], [0.5, 0.5]])], 2.0)
    np.testing.assert_allclose(batch.predict(None)[0], [mean / (1 + 2 * spread), [0.5, 0.5]], rtol=1e-6)
    with pytest.raises(ValueError, match="at least one member, got none"):
        EnsemblePolicy([])
    for slowdown in (-1.0, float("nan"), float("inf"), True, "2"):
        with pytest.raises(ValueError, match=r"slowdown must be a finite number >= 0, got"):
            EnsemblePolicy(members, slowdown)  # type: ignore[arg-type]


def _tiny_ppo(seed: int) -> Any:
    from stable_baselines3 import PPO

    env = make_training_env(ENV_ID, {}, None, False)
    return PPO("MultiInputPolicy", env, policy_kwargs={"net_arch": [8]}, seed=seed, device="cpu"), env


def test_an_ensemble_saves_as_one_zip_and_loads_as_the_mean_of_its_members(tmp_path: Path) -> None:
    zips = []
    for seed in (3, 4):
        model, env = _tiny_ppo(seed)
        model.save(tmp_path / f"m{seed}.zip")
        zips.append(tmp_path / f"m{seed}.zip")
    path = tmp_path / "ensemble.zip"
    save_ensemble(path, zips, "ppo", [3, 4])
    assert is_ensemble(path) and not is_ensemble(zips[0]) and infer_algorithm(path) == "ensemble"
    assert ensemble_document(path)["member_seeds"] == [3, 4]
    # Loaded by path alone, with no agent card: the zip says it is an ensemble.
    name, ensemble = load_agent(str(path), env)
    assert name == "ensemble" and isinstance(ensemble, EnsemblePolicy) and len(ensemble.models) == 2
    observation, _ = env.reset(seed=VALIDATION_SEED)
    members = [load_agent(str(z), env)[1].predict(observation, deterministic=True)[0] for z in zips]
    assert not np.allclose(members[0], members[1])  # both count
    np.testing.assert_allclose(ensemble.predict(observation)[0], np.mean(np.clip(members, -1, 1), axis=0), rtol=1e-5, atol=1e-7)
    env.close()
    with pytest.raises(ValueError, match="a seed for each member, got 2 members and 1 seeds"):
        save_ensemble(tmp_path / "bad.zip", zips, "ppo", [3])
    with pytest.raises(ValueError, match=r"member '.*missing\.zip' is not a file"):
        save_ensemble(tmp_path / "bad.zip", [zips[0], tmp_path / "missing.zip"], "ppo", [3, 4])
    with pytest.raises(ValueError, match="is not an ensemble's zip"):
        load_ensemble(zips[0])
    with pytest.raises(ValueError, match=r"members are models of one of ppo, sac, td3, got 'bc'"):
        save_ensemble(tmp_path / "bad.zip", zips, "bc", [3, 4])
    with pytest.raises(ValueError, match=r"is an ensemble's zip, not a ppo model: name it without ppo:"):
        load_agent(f"ppo:{path}")
    assert not (tmp_path / "bad.zip").exists() and not (tmp_path / "bad.partial").exists()


def test_an_ensemble_size_below_one_is_refused_by_name() -> None:
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="ensemble"):
            ImitationConfig.from_entry({**TINY_DAGGER, "ensemble": bad}, "dagger")


def _weights(path: Path) -> dict[str, torch.Tensor]:
    _, model = load_agent(str(path))
    return dict(model.policy.state_dict())


def test_smoke_dagger_ensemble_trains_its_members_side_by_side_and_acts_their_mean(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    config = tmp_path / "dagger.yml"
    config.write_text(yaml.safe_dump({ENV_ID: {**TINY_DAGGER, "ensemble": 2}}))
    out = tmp_path / "run"
    # Seed 1 of a 2-learner ensemble: members 2 and 3.
    result = train_imitation(ImitationSpec("dagger", ENV_ID, 1, out, config=config, eval_episodes=2), progress=False)
    final, best = result["final"], result["best"]
    assert final["model"] == "model.zip" and best["model"] == "best_model.zip"
    assert final["member_seeds"] == [2, 3] and len(final["members"]) == 2 and final["episodes"] == 2
    # Each record holds its members' records of the models it averages: their last, and their best.
    for m, seed in enumerate((2, 3)):
        member_metrics = json.loads((out / "members" / f"seed_{seed}" / "metrics.json").read_text())
        assert final["members"][m] == member_metrics[-1]
        assert best["members"][m] == max(member_metrics, key=lambda r: (r["success_rate"], -r["collision_rate"]))
    assert json.loads((out / "metrics.json").read_text()) == [final, best]
    walls = [json.loads((out / "members" / f"seed_{m}" / "checkpoint" / "state.json").read_text())["wall_s"] for m in (2, 3)]
    assert final["wall_s"] >= max(walls)
    assert json.loads((out / "agent.json").read_text())["algorithm"] == "ensemble"
    assert ensemble_document(out / "best_model.zip")["member_seeds"] == [2, 3]
    # Member 3 is the run that seed 3 makes without the ensemble key, bit for bit.
    single = tmp_path / "single.yml"
    single.write_text(yaml.safe_dump({ENV_ID: TINY_DAGGER}))
    alone = tmp_path / "alone"
    train_imitation(ImitationSpec("dagger", ENV_ID, 3, alone, config=single, eval_episodes=2), progress=False)
    alone_weights, member_weights = _weights(alone / "best_model.zip"), _weights(out / "members" / "seed_3" / "best_model.zip")
    assert list(alone_weights) == list(member_weights)
    for key, value in alone_weights.items():
        assert torch.equal(value, member_weights[key]), key
    # Scored through the evaluator as any agent; a rerun finds both members finished and changes nothing.
    summary = evaluate(ENV_ID, "agent", 2, TEST_SEED, agent=str(out / "best_model.zip"), progress=False)
    assert summary["algorithm"] == "ensemble" and summary["episodes"] == 2
    metrics = [json.loads((out / "members" / f"seed_{m}" / "metrics.json").read_text()) for m in (2, 3)]
    again = train_imitation(ImitationSpec("dagger", ENV_ID, 1, out, config=config, eval_episodes=2), progress=False)
    assert [json.loads((out / "members" / f"seed_{m}" / "metrics.json").read_text()) for m in (2, 3)] == metrics
    assert again["final"]["success_rate"] == final["success_rate"]
    assert again["best"] == {**best, "wall_s": again["best"]["wall_s"]}
    # Packaged and loaded as pretrained:NAME; its card names the members and the checkpoints it ships.
    (tmp_path / "eval.json").write_text(json.dumps(summary))
    monkeypatch.setattr(agents.loading, "PRETRAINED_DIR", tmp_path / "pretrained")
    folder = package_agent(out, "tiny-ensemble", tmp_path / "eval.json", destination=tmp_path / "pretrained")
    card = json.loads((folder / "card.json").read_text())
    steps = " and ".join(f"{m['timesteps']:,}" for m in best["members"])
    assert card["budget"] == (
        "an ensemble of 2 learners (seeds 2, 3) trained side by side, 700 env steps each; the shipped model is the "
        f"ensemble of each member's best validation checkpoint, at {steps} steps"
    )
    name, policy = load_agent("pretrained:tiny-ensemble", make_training_env(ENV_ID, {}, None, False))
    assert name == "ensemble" and len(policy.models) == 2


def test_an_ensemble_cards_budget_says_where_a_member_was_stopped(tmp_path: Path) -> None:
    from agents.pretrained import _budget

    config = {"seed": 1, "steps": 1000, "hyperparams": {"ensemble": 2}}
    states = {seed: tmp_path / "members" / f"seed_{seed}" / "checkpoint" / "state.json" for seed in (2, 3)}
    for seed, steps in ((2, 1000), (3, 600)):
        states[seed].parent.mkdir(parents=True)
        states[seed].write_text(json.dumps({"steps": steps, "wall_s": 1.0}))
    whole = "an ensemble of 2 learners (seeds 2, 3) trained side by side, 1,000 env steps each"
    assert _budget(config, tmp_path) == f"{whole} (stopped at 1,000 and 600)"
    states[3].write_text(json.dumps({"steps": 1003, "wall_s": 1.0}))
    assert _budget(config, tmp_path) == whole
