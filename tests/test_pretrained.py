"""Shipped agents: packaging with a model card, ``pretrained:NAME``, and each shipped agent's check figure."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

import agents.loading
from agents.evaluation import evaluate
from agents.loading import load_agent, pretrained_names
from agents.pretrained import (
    CHECK_EPISODES,
    CHECK_TOLERANCE,
    MAX_MODEL_BYTES,
    _budget,
    _chosen_at,
    _portable_command,
    episode_outcomes,
    model_card_markdown,
    package_agent,
)
from agents.seeds import TEST_SEED
from agents.training import RunSpec, train


def test_a_packaged_agent_loads_as_pretrained_and_its_card_holds_the_run(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    env_id = "NewtonPF/PlanarReachEasy-v1"
    config = tmp_path / "ppo.yml"
    entry = {"policy": "MultiInputPolicy", "n_timesteps": 128, "n_steps": 64, "batch_size": 64, "n_epochs": 1}
    config.write_text(yaml.safe_dump({env_id: {**entry, "policy_kwargs": "dict(net_arch=[16])"}}))
    run = tmp_path / "run"
    train(RunSpec("ppo", env_id, 0, run, config=config, eval_freq=128, eval_episodes=1), progress=False)
    summary = evaluate(env_id, "agent", 3, TEST_SEED, agent=str(run / "best_model.zip"), progress=False)
    (tmp_path / "eval.json").write_text(json.dumps(summary))
    (tmp_path / "eval_project.json").write_text(json.dumps({**summary, "safety_filter": "project"}))
    with pytest.raises(ValueError, match=r"scored the agent with safety_filter 'project', but it trained with False"):
        package_agent(run, "tiny", tmp_path / "eval_project.json", destination=tmp_path / "unused")
    monkeypatch.setattr(agents.loading, "PRETRAINED_DIR", tmp_path / "pretrained")
    folder = package_agent(run, "tiny", tmp_path / "eval.json", destination=tmp_path / "pretrained")
    assert pretrained_names() == ["tiny"]
    card = json.loads((folder / "card.json").read_text())
    assert card["algo"] == "ppo" and card["seed"] == 0 and card["test"]["episodes"] == 3
    assert card["check"]["episodes"] == 3 and card["test"]["success_rate"] == summary["success_rate"]
    assert card["check"]["outcomes"] == episode_outcomes(summary["per_episode"]) and len(card["check"]["outcomes"]) == 3
    markdown = (folder / "MODEL_CARD.md").read_text()
    assert "## Retrain" in markdown and "--episodes 3` (test seeds" in markdown
    # An agent scored behind the filter: the card's command says so, so that it reproduces the figures.
    assert "--episodes 3 --safety-filter` (test seeds" in model_card_markdown({**card, "safety_filter": True})
    projected = model_card_markdown({**card, "safety_filter": "project"})
    assert "--episodes 3 --safety-filter project` (test seeds" in projected and "safety filter on, projecting" in projected
    name, _ = load_agent("pretrained:tiny")
    assert name == "ppo"
    with pytest.raises(ValueError, match="no pretrained agent 'huge'; shipped: tiny"):
        load_agent("pretrained:huge")
    (tmp_path / "other.json").write_text(json.dumps({**summary, "env_id": "NewtonPF/PlanarReach-v1"}))
    with pytest.raises(ValueError, match="is not an evaluation of an agent on NewtonPF/PlanarReachEasy-v1"):
        package_agent(run, "tiny", tmp_path / "other.json", destination=tmp_path / "pretrained")


def test_a_waypoint_cards_budget_names_its_scenes_and_an_ensembles_members(tmp_path: Path) -> None:
    hyper = {"n_scenes": 8000, "n_candidates": 16}
    single = _budget({"seed": 0, "hyperparams": hyper}, tmp_path)
    assert single == "8,000 training scenes, each with the direct route and 16 waypoints run in the model"
    ensemble = _budget({"seed": 1, "hyperparams": {**hyper, "ensemble": 2}}, tmp_path)
    assert ensemble == f"an ensemble of 2 scorers (seeds 2, 3) trained side by side, each on its own {single}"


def test_outcomes_are_one_letter_per_episode() -> None:
    success, collision, timeout = ({"success": s, "collision": c} for s, c in ((True, False), (False, True), (False, False)))
    assert episode_outcomes([success, collision, timeout, timeout]) == "SCTT"


def test_a_cards_budget_says_which_checkpoint_ships_and_what_chose_it(tmp_path: Path) -> None:
    from agents.reselection import RESELECTED_MODEL, RESELECTION_JSON

    records = [{"timesteps": t, "success_rate": r, "collision_rate": 0.0} for t, r in ((100, 0.5), (200, 0.7), (300, 0.7))]
    (tmp_path / "metrics.json").write_text(json.dumps(records))
    assert _chosen_at(tmp_path, "best_model.zip").endswith("its best validation checkpoint, at 200 steps")
    assert _chosen_at(tmp_path, RESELECTED_MODEL) == ""  # not reselected: nothing to say
    # --top 5 asked for, but the run kept only three checkpoints to score.
    document = {"chosen": 300, "top": 5, "episodes": 300, "candidates": [{"timesteps": t} for t in (100, 200, 300)]}
    (tmp_path / RESELECTION_JSON).write_text(json.dumps(document))
    chosen = _chosen_at(tmp_path, RESELECTED_MODEL)
    assert "`newtonpf reselect` chose, at 300 steps" in chosen and "top 3 " in chosen and "300 further" in chosen
    assert _chosen_at(tmp_path, "model.zip") == ""


def test_a_cards_command_retrains_into_runs_name_wherever_the_run_was() -> None:
    argv = ["/venv/bin/newtonpf", "train", "--algo", "waypoint", "--out", "/work/runs/waypoint_medium_s0_v3", "--quiet"]
    assert _portable_command(argv, "waypoint-medium") == "newtonpf train --algo waypoint --out runs/waypoint-medium --quiet"
    assert _portable_command(None, "x") is None
    assert _portable_command(["newtonpf", "train", "--out=/abs/run"], "x") == "newtonpf train --out runs/x"
    # A config outside the repository becomes the shipped file with the same hyperparameters for the env.
    from agents.zoo_config import config_path, read_entry

    env_id = "NewtonPF/PlanarReachEasy-v1"
    argv = ["newtonpf", "train", "--algo", "ppo", "--env", env_id, "--config", "/tmp/copy.yml", "--out", "/tmp/r"]
    shipped = {"algo": "ppo", "env_id": env_id, "hyperparams": read_entry(config_path("ppo"), env_id)}
    assert _portable_command(argv, "p", shipped) == f"newtonpf train --algo ppo --env {env_id} --out runs/p"
    residual = {"algo": "ppo", "env_id": env_id, "hyperparams": read_entry(config_path("residual_ppo"), env_id)}
    expected = f"newtonpf train --algo ppo --env {env_id} --config agents/configs/residual_ppo.yml --out runs/p"
    assert _portable_command(argv, "p", residual) == expected
    unknown = {**shipped, "hyperparams": {"policy": "MultiInputPolicy", "n_timesteps": 7}}
    assert _portable_command(argv, "p", unknown) == " ".join([*argv[:-1], "runs/p"])  # left as it was


@pytest.mark.slow
@pytest.mark.parametrize("name", pretrained_names())
def test_every_shipped_agent_loads_and_reaches_its_cards_success(name: str) -> None:
    folder = agents.loading.PRETRAINED_DIR / name
    card = json.loads((folder / "card.json").read_text())
    assert (folder / "model.zip").stat().st_size <= MAX_MODEL_BYTES and (folder / "MODEL_CARD.md").is_file()
    check = card["check"]
    assert check["episodes"] == CHECK_EPISODES
    summary = evaluate(
        card["env_id"], "agent", check["episodes"], check["seed"], agent=f"pretrained:{name}",
        safety_filter=card["safety_filter"], progress=False,
    )  # fmt: skip
    # The evaluation is deterministic; the tolerance, two episodes of forty, absorbs float differences between machines.
    # Episode by episode, so that a low-rate agent cannot fall to nothing, or trade its successes for crashes, unseen.
    outcomes = episode_outcomes(summary["per_episode"])
    differ = [i for i, (now, then) in enumerate(zip(outcomes, check["outcomes"], strict=True)) if now != then]
    assert len(differ) <= CHECK_TOLERANCE, f"episodes {differ} now end {outcomes}, the card says {check['outcomes']}"
    # The tolerance must not let an agent that reached a scene fall to reaching none.
    assert outcomes.count("S") >= min(1, check["outcomes"].count("S")), f"no success left: {outcomes}"
