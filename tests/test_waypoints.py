"""Learned waypoints: the model-run labels agree with the lookahead, and a tiny run trains, loads and acts."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml

import gym_newtonpf  # noqa: F401  (registers the ids)
from agents.evaluation import evaluate
from agents.loading import load_agent
from agents.seeds import TEST_SEED
from agents.waypoints import (
    LearnedWaypointPolicy,
    Scorer,
    ScorerEnsemble,
    WaypointConfig,
    candidate_dim,
    load_scorer,
    route_geometry,
    route_outcomes,
    scene_features,
    train_waypoints,
)
from controllers.lookahead import choose_route
from gym_newtonpf.expert import ControllerPolicy


def test_route_outcomes_agree_with_the_lookaheads_choice() -> None:
    env = gym.make("NewtonPF/PlanarReach-v1")
    policy = ControllerPolicy(env, "newton", lookahead=6, seed=3)
    checked = 0
    for seed in range(8):
        env.reset(seed=seed)
        field = dataclasses.replace(env.unwrapped.field, params=policy.potential_params)
        q0 = env.unwrapped.joint_angles
        outcomes = route_outcomes(policy, field, q0, 6)
        route = choose_route(
            policy.make_controller, field, q0, policy.waypoint_rng(field), n_waypoints=6, horizon=policy.horizon,
            tolerance=policy.tolerance,
        )  # fmt: skip
        reached = outcomes["reached"]
        assert outcomes["candidates"].shape == (len(reached), 4) and outcomes["candidates"][0, 3] == 1.0
        # The lookahead takes the first candidate that reaches the goal: the direct route, or waypoint i.
        first = int(np.argmax(reached)) if reached.any() else None
        assert route.found == (first is not None)
        if first is not None:
            assert (route.waypoint is None) == (first == 0)
            if first > 0:
                np.testing.assert_allclose(outcomes["candidates"][first, :3], route.waypoint, atol=1e-6)  # stored in float32
            checked += 1
    assert checked >= 4
    env.close()


def test_smoke_waypoint_trains_loads_and_acts_through_the_evaluator(tmp_path: Path) -> None:
    config = tmp_path / "waypoint.yml"
    config.write_text(
        yaml.safe_dump({"NewtonPF/PlanarReach-v1": {"n_scenes": 4, "n_candidates": 3, "epochs": 2, "hidden": [16]}})
    )
    out = tmp_path / "run"
    result = train_waypoints("NewtonPF/PlanarReach-v1", 0, out, config, eval_episodes=2, progress=False)
    assert result["final"]["scenes"] == 4 and result["final"]["candidates"] <= 4 * 4
    assert len(list((out / "outcomes").glob("scenes_*.npz"))) == 1
    env = gym.make("NewtonPF/PlanarReach-v1")
    name, policy = load_agent(str(out / "model.zip"), env)
    assert name == "waypoint" and isinstance(policy, LearnedWaypointPolicy)
    summary = evaluate("NewtonPF/PlanarReach-v1", "agent", 2, TEST_SEED, agent=str(out / "model.zip"), progress=False)
    assert summary["algorithm"] == "waypoint" and summary["episodes"] == 2
    # A rerun keeps the outcomes it has and refits to the same scorer.
    again = train_waypoints("NewtonPF/PlanarReach-v1", 0, out, config, eval_episodes=2, progress=False)
    assert again["final"]["candidates"] == result["final"]["candidates"]
    assert json.loads((out / "metrics.json").read_text())[0]["success_rate"] == result["final"]["success_rate"]
    # From scratch in another folder the same command gives the same weights, bit for bit: a model card's command
    # retrains its shipped scorer exactly on the machine that trained it.
    fresh = train_waypoints("NewtonPF/PlanarReach-v1", 0, tmp_path / "fresh", config, eval_episodes=2, progress=False)
    first, _ = Scorer.load(out / "model.zip")
    second, _ = Scorer.load(Path(fresh["model"]))
    weights, again_weights = first.net.state_dict(), second.net.state_dict()
    assert list(weights) == list(again_weights)
    for key, value in weights.items():
        assert torch.equal(value, again_weights[key]), key
    env.close()


def test_the_scorer_picks_the_best_scored_candidate_and_the_direct_route_on_a_tie() -> None:
    env = gym.make("NewtonPF/PlanarReach-v1")
    env.reset(seed=0)
    field = env.unwrapped.field
    features = scene_features(field, env.unwrapped.joint_angles, 16)
    scorer = Scorer(features.shape[0], candidate_dim(16), (8,), seed=0)
    for parameter in scorer.net.parameters():
        parameter.data.zero_()  # every candidate scores 0: a tie
    policy = LearnedWaypointPolicy(env, scorer, n_candidates=4, obstacle_slots=16)
    observation, _ = env.reset(seed=0)
    policy.predict(observation)
    assert policy.chosen == [None]
    assert WaypointConfig.from_entry({"n_scenes": 3}).n_candidates == 16
    env.close()


def test_route_geometry_measures_clearance_along_the_straight_lines() -> None:
    # One obstacle of radius 0.1 at (1, 0, 0); goal at (2, 0, 0); waypoint at (1, 1, 0); start at the origin.
    slots = 2
    scene = np.zeros((1, 3 + 1 + 5 * slots), dtype=np.float32)
    scene[0, :3] = (2.0, 0.0, 0.0)
    scene[0, 4:9] = (1.0, 0.0, 0.0, 0.1, 1.0)
    candidate = np.array([[1.0, 1.0, 0.0, 0.0]], dtype=np.float32)
    geometry = route_geometry(scene, candidate, np.zeros((1, 3)), slots)[0]
    np.testing.assert_allclose(geometry[0], np.sqrt(2.0), rtol=1e-6)  # waypoint to goal
    np.testing.assert_allclose(geometry[1], 0.9, rtol=1e-6)  # the waypoint's own clearance
    np.testing.assert_allclose(geometry[2], np.sqrt(0.5) - 0.1, rtol=1e-6)  # waypoint-goal passes at sqrt(1/2)
    np.testing.assert_allclose(geometry[4], -0.1, atol=1e-6)  # start-goal runs through the obstacle's centre
    np.testing.assert_allclose(geometry[5:8], (0.0, -1.0, 0.0), atol=1e-6)  # the obstacle relative to the waypoint
    np.testing.assert_array_equal(geometry[8:], 0.0)  # padding


def test_an_ensemble_scores_by_its_members_mean_logit_and_saves_them_all(tmp_path: Path) -> None:
    members = [Scorer(6, 5, (8,), seed=seed) for seed in (3, 4)]
    ensemble = ScorerEnsemble(members, [3, 4])
    rng = np.random.default_rng(0)
    scene, candidates = rng.normal(size=6).astype(np.float32), rng.normal(size=(7, 5)).astype(np.float32)
    scores = ensemble.score(scene, candidates)
    assert scores.shape == (7,) and scores.dtype == np.float32
    np.testing.assert_allclose(scores, (members[0].score(scene, candidates) + members[1].score(scene, candidates)) / 2, rtol=1e-6)
    assert not np.allclose(scores, members[0].score(scene, candidates))  # both count
    ensemble.save(tmp_path / "model.zip", {"n_candidates": 5})
    loaded, document = load_scorer(tmp_path / "model.zip")
    assert isinstance(loaded, ScorerEnsemble) and loaded.seeds == [3, 4] and document["n_candidates"] == 5
    np.testing.assert_array_equal(loaded.score(scene, candidates), scores)
    members[0].save(tmp_path / "single.zip", {})
    single, _ = load_scorer(tmp_path / "single.zip")
    assert isinstance(single, Scorer)
    np.testing.assert_array_equal(single.score(scene, candidates), members[0].score(scene, candidates))
    with pytest.raises(ValueError, match=r"differ in their sizes"):
        ScorerEnsemble([members[0], Scorer(6, 5, (4,))], [0, 1])
    with pytest.raises(ValueError, match=r"at least one scorer and a seed for each, got 2 and 1"):
        ScorerEnsemble(members, [3])
    with pytest.raises(ValueError, match=r"ensemble must be"):
        WaypointConfig.from_entry({"n_scenes": 3, "ensemble": 0})


def test_smoke_waypoint_ensemble_trains_each_member_as_its_own_run_and_acts(tmp_path: Path) -> None:
    from agents.comparison import _training_progress

    entry = {"n_scenes": 4, "n_candidates": 3, "epochs": 2, "hidden": [16]}
    config = tmp_path / "waypoint.yml"
    config.write_text(yaml.safe_dump({"NewtonPF/PlanarReach-v1": {**entry, "ensemble": 2}}))
    out = tmp_path / "run"
    # Seed 1 of a 2-scorer ensemble: members 2 and 3, so that seed 0's (0 and 1) are not among them.
    result = train_waypoints("NewtonPF/PlanarReach-v1", 1, out, config, eval_episodes=2, progress=False)
    final = result["final"]
    assert final["member_seeds"] == [2, 3] and final["scenes"] == 8 and len(final["members"]) == 2
    assert 1 <= final["heldout_scenes"] <= 2 and 0.0 <= final["heldout_pick_reaches"] <= final["heldout_any_reaches"] <= 1.0
    assert final["wall_s"] >= max(m["wall_s"] for m in final["members"])
    assert _training_progress(out) == (8, 8)
    ensemble, _ = load_scorer(out / "model.zip")
    assert isinstance(ensemble, ScorerEnsemble) and ensemble.seeds == [2, 3]
    # Member 3 is the single scorer that seed 3 trains without the ensemble key, bit for bit.
    single = tmp_path / "single.yml"
    single.write_text(yaml.safe_dump({"NewtonPF/PlanarReach-v1": entry}))
    alone = train_waypoints("NewtonPF/PlanarReach-v1", 3, tmp_path / "alone", single, eval_episodes=2, progress=False)
    alone_weights = Scorer.load(Path(alone["model"]))[0].net.state_dict()
    member_weights = ensemble.members[1].net.state_dict()
    assert list(alone_weights) == list(member_weights)
    for key, value in alone_weights.items():
        assert torch.equal(value, member_weights[key]), key
    summary = evaluate("NewtonPF/PlanarReach-v1", "agent", 2, TEST_SEED, agent=str(out / "model.zip"), progress=False)
    assert summary["algorithm"] == "waypoint" and summary["episodes"] == 2
    # A rerun finds every member's outcomes and gives the same ensemble.
    chunks = sorted(p.stat().st_mtime_ns for p in (out / "members").glob("*/outcomes/*.npz"))
    again = train_waypoints("NewtonPF/PlanarReach-v1", 1, out, config, eval_episodes=2, progress=False)
    assert sorted(p.stat().st_mtime_ns for p in (out / "members").glob("*/outcomes/*.npz")) == chunks
    assert again["final"]["success_rate"] == final["success_rate"]
    assert again["final"]["heldout_pick_reaches"] == final["heldout_pick_reaches"]


def test_an_ensemble_member_that_fails_raises_its_error(tmp_path: Path) -> None:
    config = tmp_path / "waypoint.yml"
    config.write_text(yaml.safe_dump({"NewtonPF/PlanarReach-v1": {"n_scenes": 4, "n_candidates": 3, "epochs": 1, "ensemble": 2}}))
    broken = tmp_path / "run" / "members" / "seed_1" / "outcomes"
    broken.mkdir(parents=True)
    (broken / "scenes_000000.npz").write_bytes(b"not an npz")  # a chunk it takes as done, and cannot read
    with pytest.raises(ValueError, match="contains pickled"):
        train_waypoints("NewtonPF/PlanarReach-v1", 0, tmp_path / "run", config, eval_episodes=1, progress=False)
