"""Behaviour cloning and DAgger (agents/imitation.py): smoke runs, the fit, DAgger against BC, resuming."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from agents.imitation import (
    DAMPER_LOSS_FORMS,
    HELDOUT_SHARE,
    DamperLoss,
    Dataset,
    ImitationConfig,
    ImitationSpec,
    _new_model,
    _pairs_to_come,
    _training_seeds,
    breaks_bound,
    collect,
    fit,
    on_policy_rmse,
    proximity_weights,
    train_imitation,
)
from agents.loading import load_agent
from agents.seeds import VALIDATION_SEED
from agents.training import make_training_env
from conftest import kill_when_checkpointed
from controllers.newton import DampingParams
from gym_newtonpf.expert import DAMPER_FRACTION, ControllerPolicy

ENV_ID = "NewtonPF/PlanarReachEasy-v1"
SMALL_NET = "dict(net_arch=dict(pi=[128, 128], vf=[64]), log_std_init=-2.0)"


def write_config(tmp_path: Path, algo: str, **entry: object) -> Path:
    """A config for the reactive expert (cheap labels), small nets."""
    path = tmp_path / f"{algo}.yml"
    base = {"policy": "MultiInputPolicy", "epochs": 10, "policy_kwargs": SMALL_NET, "expert_lookahead": 0}
    path.write_text(yaml.safe_dump({ENV_ID: {**base, **entry}}))
    return path


@pytest.mark.parametrize(("algo", "safety_weight"), [("bc", 0.0), ("dagger", 0.0), ("dagger", 1.0)])
def test_smoke_imitation_trains_saves_loads_and_predicts(tmp_path: Path, algo: str, safety_weight: float) -> None:
    entry: dict[str, object] = {"n_timesteps": 900, "epochs": 2, "safety_weight": safety_weight}
    if algo == "dagger":
        entry.update(demo_timesteps=500, round_timesteps=200)
    if safety_weight:
        entry["proximity_weight"] = 1.0  # the fit's weighted action loss too
        entry["takeover_distance"] = 0.005  # and the expert's takeover in the learner's rounds
    config = write_config(tmp_path, algo, **entry)
    result = train_imitation(ImitationSpec(algo, ENV_ID, 0, tmp_path / "run", config=config, eval_episodes=2), progress=False)
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    # Episodes finish even past a round's budget, so DAgger's round count depends on their lengths.
    assert (len(metrics) == 1) if algo == "bc" else (len(metrics) >= 2)
    assert metrics[-1]["timesteps"] >= 900 and [r["round"] for r in metrics] == list(range(len(metrics)))
    assert result["final"] == metrics[-1] and 0.0 <= metrics[-1]["success_rate"] <= 1.0
    assert metrics[0]["taken_over_steps"] == 0  # the expert's own demonstrations
    if safety_weight:
        # A barely fitted learner breaks the bound near obstacles, so the expert takes some of its ticks.
        assert sum(r["taken_over_steps"] for r in metrics[1:]) > 0
    else:
        assert all(r["taken_over_steps"] == 0 for r in metrics)
    with np.load(tmp_path / "run" / "checkpoint" / "dataset.npz") as archive:
        stored = sorted(name for name in archive.files if name.startswith("extra_"))
        assert stored == (["extra_gaps", "extra_rows"] if safety_weight else [])
        if safety_weight:
            assert archive["extra_rows"].shape == (len(archive["actions"]), 15, 15)
        pairs = len(archive["actions"])
    env = make_training_env(ENV_ID, {}, None, False)
    # The room the run reserved at its start holds all of its pairs, so its data never had to grow.
    assert pairs <= _pairs_to_come(900, env)
    name, model = load_agent(str(tmp_path / "run" / "model.zip"), env)
    assert name == "ppo"  # saved as a PPO model: PPO can fine-tune it, the evaluator loads it
    observation, _ = env.reset(seed=VALIDATION_SEED)
    action, _ = model.predict(observation, deterministic=True)
    assert action.shape == (15,)
    env.close()


def test_the_data_set_grows_in_place_saves_and_loads_its_columns_and_slices_without_copying(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    states = [
        (
            {"observation": rng.normal(size=4), "desired_goal": rng.normal(size=2)},
            rng.normal(size=3),
            i // 7,
            rng.normal(size=(3, 3)),
        )
        for i in range(2 * Dataset.INITIAL_CAPACITY + 5)  # past the first allocation twice
    ]
    dataset = Dataset()
    for observation, action, episode, rows in states:
        dataset.add(observation, action, episode, {"rows": rows})
    assert len(dataset) == len(states)
    observations, actions = dataset.arrays()
    np.testing.assert_array_equal(actions, np.array([s[1] for s in states], dtype=np.float32))
    np.testing.assert_array_equal(observations["desired_goal"], np.array([s[0]["desired_goal"] for s in states], np.float32))
    np.testing.assert_array_equal(dataset.extra_arrays()["rows"], np.array([s[3] for s in states], dtype=np.float32))
    np.testing.assert_array_equal(dataset.episode_ids, [s[2] for s in states])
    # The held-out pairs (the first episodes') and the rest are each one run of pairs: views, not copies.
    heldout = dataset.episode_ids < 20
    for mask in (heldout, ~heldout):
        selected, labels = dataset.arrays(mask)
        assert np.shares_memory(labels, actions)
        assert np.shares_memory(dataset.extra_arrays(mask)["rows"], dataset.extra_arrays()["rows"])
        np.testing.assert_array_equal(labels, actions[mask])
        np.testing.assert_array_equal(selected["observation"], observations["observation"][mask])
    scattered = np.arange(len(states)) % 3 == 0
    np.testing.assert_array_equal(dataset.arrays(scattered)[1], actions[scattered])
    np.testing.assert_array_equal(dataset.extra_arrays(scattered)["rows"], dataset.extra_arrays()["rows"][scattered])
    # The file holds the documented columns; loading a prefix gives that prefix.
    dataset.save(tmp_path / "dataset.npz")
    with np.load(tmp_path / "dataset.npz") as archive:
        assert sorted(archive.files) == ["actions", "episode_ids", "extra_rows", "obs_desired_goal", "obs_observation"]
        assert len(archive["actions"]) == len(states)
    loaded = Dataset.load(tmp_path / "dataset.npz", 100)
    assert len(loaded) == 100
    np.testing.assert_array_equal(loaded.arrays()[1], actions[:100])
    loaded.add(*states[0][:3], {"rows": states[0][3]})  # a loaded data set goes on growing
    np.testing.assert_array_equal(loaded.actions[-1], actions[0])
    np.testing.assert_array_equal(loaded.extra_arrays()["rows"][:100], dataset.extra_arrays()["rows"][:100])


def test_the_data_set_refuses_a_state_of_other_keys_or_shapes_and_writes_through_its_views(tmp_path: Path) -> None:
    dataset = Dataset()
    dataset.add({"observation": np.zeros(4)}, np.zeros(3), 0, {"rows": np.zeros((3, 3))})
    with pytest.raises(ValueError, match=r"a state with columns \['actions', 'episode_ids', 'obs_observation'\] cannot join"):
        dataset.add({"observation": np.zeros(4)}, np.zeros(3), 0)
    with pytest.raises(ValueError, match=r"obs_observation has shape \(5,\), the data set's \(4,\)"):
        dataset.add({"observation": np.zeros(5)}, np.zeros(3), 0, {"rows": np.zeros((3, 3))})
    with pytest.raises(ValueError, match=r"mask must be a boolean array of shape \(1,\), got bool \(2,\)"):
        dataset.arrays(np.ones(2, dtype=bool))
    with pytest.raises(ValueError, match=r"mask must be a boolean array of shape \(1,\), got int64 \(1,\)"):
        dataset.arrays(np.ones(1, dtype=np.int64))
    with pytest.raises(TypeError):
        dataset.add({"observation": np.zeros(4)}, np.zeros(3), 2.7, {"rows": np.zeros((3, 3))})
    with pytest.raises(ValueError, match="capacity"):
        dataset.reserve(0)
    assert len(dataset) == 1
    with pytest.raises(ValueError, match="read-only"):
        dataset.actions[0] = 1.0  # the data set is only appended to, never rewritten through its views
    dataset.save(tmp_path / "one.npz")
    with pytest.raises(ValueError, match=r"holds 1 pairs of actions, fewer than the 2 asked for"):
        Dataset.load(tmp_path / "one.npz", 2)


def test_imitation_configs_refuse_bad_keys_and_budgets(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"dagger config: unknown keys \['rounds'\]"):
        ImitationConfig.from_entry(
            {"n_timesteps": 10, "demo_timesteps": 5, "round_timesteps": 5, "epochs": 1, "rounds": 3}, "dagger"
        )
    with pytest.raises(ValueError, match=r"demo_timesteps \(50\) must not exceed n_timesteps \(10\)"):
        ImitationConfig.from_entry({"n_timesteps": 10, "demo_timesteps": 50, "round_timesteps": 5, "epochs": 1}, "dagger")
    with pytest.raises(ValueError, match=r"dagger config: missing keys \['round_timesteps'\]"):
        ImitationConfig.from_entry({"n_timesteps": 10, "demo_timesteps": 5, "epochs": 1}, "dagger")
    assert ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1}, "bc").demo_timesteps == 10
    assert ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "safety_weight": "1e-2"}, "bc").safety_weight == 0.01
    with pytest.raises(ValueError, match=r"safety_weight must be >= 0, got -1\.0"):
        ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "safety_weight": -1}, "bc")
    with pytest.raises(ValueError, match=r"safety_distance must be >= 0, got -0\.1"):
        ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "safety_distance": -0.1}, "bc")
    with pytest.raises(ValueError, match=r"safety_loss must be one of scale, hinge, got 'cube'"):
        ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "safety_loss": "cube"}, "bc")
    for bad in (0, -1.0, float("inf"), "big", True):
        with pytest.raises(ValueError, match=r"max_grad_norm must be a (finite )?number > 0 or null, got "):
            ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "max_grad_norm": bad}, "bc")
    assert ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "max_grad_norm": None}, "bc").max_grad_norm is None
    assert ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "max_grad_norm": "1e0"}, "bc").max_grad_norm == 1.0
    for bad in (0, -5, 1.5, "big", True):
        with pytest.raises(ValueError, match=r"fit_pairs must be an integer >= 1, got "):
            ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "fit_pairs": bad}, "bc")
    assert ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "fit_pairs": None}, "bc").fit_pairs is None
    assert ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "fit_pairs": 5}, "bc").fit_pairs == 5
    with pytest.raises(ValueError, match="algo must be one of"):
        ImitationSpec("gail", ENV_ID, 0, tmp_path)
    with pytest.raises(ValueError, match=r"expert_method must be one of newton, gradient, got 'momentum'"):
        ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "expert_method": "momentum"}, "bc")
    for bad in (0, "heavy", float("inf"), True):
        with pytest.raises(ValueError, match=rf"expert_damping must be a finite number > 0 \[m\^2\], got {bad!r}"):
            ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "expert_damping": bad}, "bc")
    with pytest.raises(ValueError, match=r"expert_damping applies to the newton method only, got it for 'gradient'"):
        ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "expert_damping": 10, "expert_method": "gradient"}, "bc")
    assert ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "expert_damping": "1e1"}, "bc").expert_damping == 10.0
    assert ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "expert_damping": None}, "bc").expert_damping is None
    dagger = {"n_timesteps": 10, "demo_timesteps": 5, "round_timesteps": 5, "epochs": 1}
    for bad in (-0.001, float("inf"), float("nan"), "near", True):
        with pytest.raises(ValueError, match=r"takeover_distance must be a (finite )?number >= 0 (\[m\] )?or null, got "):
            ImitationConfig.from_entry({**dagger, "takeover_distance": bad}, "dagger")
    with pytest.raises(ValueError, match=r"takeover_distance 0\.0 gates DAgger's learner rounds; bc has none"):
        ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "takeover_distance": 0}, "bc")
    assert ImitationConfig.from_entry({**dagger, "takeover_distance": "5e-3"}, "dagger").takeover_distance == 0.005
    assert ImitationConfig.from_entry({**dagger, "takeover_distance": None}, "dagger").takeover_distance is None


@pytest.mark.parametrize("expert", [{"expert_method": "gradient"}, {"expert_damping": 10.0}])
def test_the_configured_expert_labels(tmp_path: Path, expert: dict[str, object]) -> None:
    config = write_config(tmp_path, "bc", n_timesteps=60, epochs=1, **expert)
    train_imitation(ImitationSpec("bc", ENV_ID, 0, tmp_path / "run", config=config, eval_episodes=1), progress=False)
    dataset = Dataset.load(tmp_path / "run" / "checkpoint" / "dataset.npz", 1)
    observations, labels = dataset.arrays()
    env = make_training_env(ENV_ID, {}, None, False)
    env.reset(seed=next(_training_seeds(0)))  # the run's first scene: its first label is at that scene's start
    first = {key: value[0] for key, value in observations.items()}
    damping = DampingParams(10.0, 10.0) if "expert_damping" in expert else None
    configured = ControllerPolicy(env, str(expert.get("expert_method", "newton")), lookahead=0, damping=damping)
    np.testing.assert_array_equal(labels[0], configured.predict(first)[0])
    default = ControllerPolicy(env, "newton", lookahead=0).predict(first)[0]
    assert np.abs(default - labels[0]).max() > 0.01  # the default expert would have labelled it otherwise
    env.close()


def test_the_damper_loss_spares_the_experts_actions_and_charges_gap_closing_ones() -> None:
    import torch

    env = make_training_env("NewtonPF/PlanarReach-v1", {}, None, False)
    expert = ControllerPolicy(env, "newton", lookahead=0)
    dataset = Dataset()
    collect(env, expert, None, itertools.count(VALIDATION_SEED), 400, dataset, 0, gap_rows=True)
    _, actions = dataset.arrays()
    extras = dataset.extra_arrays()
    gaps, rows = torch.as_tensor(extras["gaps"]), torch.as_tensor(extras["rows"])
    toward = torch.sign(rows.sum(dim=1))
    for form in DAMPER_LOSS_FORMS:
        loss = DamperLoss(extras["gaps"], extras["rows"], 1.0, DAMPER_FRACTION, env.unwrapped.max_joint_step, form)
        # The expert's own (damped) actions pass: up to float32 rounding of the stored labels.
        assert float(loss.penalty(torch.as_tensor(actions), gaps, rows)) < 1e-6, form
        # Full speed straight into every link's nearest gap: the damper would cut it, so the loss charges it.
        assert float(loss.penalty(toward, gaps, rows)) > 1e-3, form
        # Any action that closes no gap costs nothing.
        assert float(loss.penalty(-toward * 0.0, gaps, rows)) == 0.0, form
    # The hinge grows with the push where the scale's form saturates: twice the push, more than twice the charge.
    hinge = DamperLoss(extras["gaps"], extras["rows"], 1.0, DAMPER_FRACTION, env.unwrapped.max_joint_step, "hinge")
    assert float(hinge.penalty(toward, gaps, rows)) > 2.0 * float(hinge.penalty(0.5 * toward, gaps, rows))
    # A security distance charges what the plain bound lets through.
    strict = DamperLoss(extras["gaps"], extras["rows"], 1.0, DAMPER_FRACTION, env.unwrapped.max_joint_step, "hinge", 0.05)
    assert float(strict.penalty(0.5 * toward, gaps, rows)) > float(hinge.penalty(0.5 * toward, gaps, rows))
    env.close()


def test_breaks_bound_tests_each_links_nearest_gap_with_a_security_distance() -> None:
    step = 0.02
    gaps = np.array([0.01, np.inf])
    rows = np.array([[1.0, 0.0], [0.0, 0.0]])  # link 0 closes with joint 0; link 1 sees no obstacle
    # The damper lets link 0 close eta * 1 cm = 5 mm per tick: a quarter of full speed on joint 0.
    assert not breaks_bound(np.array([0.24, 1.0]), gaps, rows, step, 0.0)
    assert breaks_bound(np.array([0.26, 0.0]), gaps, rows, step, 0.0)
    assert not breaks_bound(np.array([-1.0, -1.0]), gaps, rows, step, 0.0)  # opening the gap is always allowed
    # A security distance of 4 mm leaves eta * 6 mm = 3 mm; of 2 cm, nothing: any closing breaks it.
    assert not breaks_bound(np.array([0.14, 0.0]), gaps, rows, step, 0.004)
    assert breaks_bound(np.array([0.16, 0.0]), gaps, rows, step, 0.004)
    assert breaks_bound(np.array([0.001, 0.0]), gaps, rows, step, 0.02)
    assert not breaks_bound(np.array([0.0, 0.0]), gaps, rows, step, 0.02)
    # The action is clipped to the box first, as SB3 acts it: 10 is full speed, 0.02 rad, within the 20.5 mm allowed.
    assert not breaks_bound(np.array([10.0, 0.0]), np.array([0.041, np.inf]), rows, step, 0.0)
    assert breaks_bound(np.array([10.0, 0.0]), np.array([0.039, np.inf]), rows, step, 0.0)


class _ConstantLearner:
    """A learner that always acts the same: 0.6 on every joint breaks the damper's bound near obstacles."""

    def __init__(self, n_joints: int) -> None:
        self.action = np.full(n_joints, 0.6, dtype=np.float32)

    def predict(self, observation: object, deterministic: bool = True) -> tuple[np.ndarray, None]:
        return self.action.copy(), None


@pytest.mark.parametrize("takeover", [None, 0.005])
def test_the_expert_takes_over_exactly_where_the_learners_action_breaks_the_bound(takeover: float | None) -> None:
    from controllers.damper import compute_gap_rows

    env = make_training_env("NewtonPF/PlanarReach-v1", {}, None, False)
    base = env.unwrapped
    expert = ControllerPolicy(env, "newton", lookahead=0)
    learner = _ConstantLearner(base.chain.n_joints)
    acted, breaks = [], []
    step = env.step

    def recording_step(action: np.ndarray) -> object:
        gaps, rows = compute_gap_rows(base.field, base.joint_angles)
        breaks.append(breaks_bound(learner.action, gaps, rows, base.max_joint_step, 0.005))
        acted.append(np.array(action))
        return step(action)

    env.step = recording_step  # type: ignore[method-assign]
    dataset = Dataset()
    steps, _, taken = collect(env, expert, learner, itertools.count(VALIDATION_SEED), 150, dataset, 0, takeover=takeover)
    assert steps == len(dataset) == len(acted)
    assert 0 < sum(breaks) < steps  # both kinds of tick occur
    for action, label, broken in zip(acted, dataset.actions, breaks, strict=True):
        # The expert's label where the learner's action breaks the bound (with the takeover), else the learner's.
        np.testing.assert_array_equal(action, label if takeover is not None and broken else learner.action)
    assert taken == (sum(breaks) if takeover is not None else 0)
    env.close()


def test_max_grad_norm_bounds_every_step_of_the_fit() -> None:
    import torch

    env = make_training_env(ENV_ID, {}, None, False)
    dataset = Dataset()
    collect(env, ControllerPolicy(env, "newton", lookahead=0), None, itertools.count(VALIDATION_SEED), 64, dataset, 0)
    observations, actions = dataset.arrays()
    steps = {}
    for bound in (None, 1e-3):
        model = _new_model(env, ImitationConfig(10, 10, 0, 1, policy_kwargs=SMALL_NET), 0)
        before = torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach().clone()
        # Plain SGD at rate 1 over one batch of all the pairs: the step taken is the (clipped) gradient itself.
        optimizer = torch.optim.SGD(model.policy.parameters(), lr=1.0)
        fit(model, optimizer, observations, -actions, 1, len(actions), 0, max_grad_norm=bound)
        after = torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach()
        steps[bound] = float(torch.linalg.vector_norm(after - before))
    assert steps[None] > 1e-2  # the unclipped gradient is far longer than the bound ...
    assert steps[1e-3] == pytest.approx(1e-3, rel=1e-3)  # ... so the clipped step has exactly the bound's length
    env.close()


def test_fit_pairs_caps_the_gradient_steps_of_each_pass_and_a_cap_at_the_data_sets_size_changes_nothing() -> None:
    import torch

    env = make_training_env(ENV_ID, {}, None, False)
    dataset = Dataset()
    collect(env, ControllerPolicy(env, "newton", lookahead=0), None, itertools.count(VALIDATION_SEED), 64, dataset, 0)
    observations, actions = dataset.arrays()
    count, epochs, batch = len(actions), 3, 8
    steps: dict[int | None, int] = {}
    weights = {}
    for cap in (None, 20, count, count + 100):
        model = _new_model(env, ImitationConfig(10, 10, 0, 1, policy_kwargs=SMALL_NET), 0)
        optimizer = torch.optim.Adam(model.policy.parameters(), lr=1e-3)
        norms: list[float] = []
        fit(model, optimizer, observations, actions, epochs, batch, 0, grad_norms=norms, pairs_per_epoch=cap)
        steps[cap] = len(norms)
        weights[cap] = torch.nn.utils.parameters_to_vector(model.policy.parameters()).detach().clone()
    assert count > 20
    assert steps[None] == epochs * -(-count // batch)
    assert steps[20] == epochs * -(-20 // batch)  # 20 pairs a pass: batches of 8, 8 and 4
    # A cap of the data set's size or more draws the same permutations as none: the same fit, bit for bit.
    for cap in (count, count + 100):
        assert steps[cap] == steps[None]
        assert torch.equal(weights[cap], weights[None])
    assert not torch.equal(weights[20], weights[None])
    for bad in (0, -3):
        with pytest.raises(ValueError, match=rf"pairs_per_epoch must be an integer >= 1, got {bad}"):
            fit(model, optimizer, observations, actions, 1, batch, 0, pairs_per_epoch=bad)
    env.close()


def test_proximity_weights_favour_the_pairs_near_obstacles_in_the_fit() -> None:
    import torch

    gaps = np.array([[0.0, 1e3], [0.01, 0.5], [0.02, 0.03], [1e3, 1e3], [-0.01, 0.5]], dtype=np.float32)
    weights = proximity_weights(gaps, 9.0, 0.02)
    assert weights is not None
    # 1 + 9 min(1, max(0, 1 - smallest gap / 2 cm)): a link inside an obstacle counts as at contact.
    np.testing.assert_allclose(weights, [10.0, 5.5, 1.0, 1.0, 10.0])
    assert proximity_weights(gaps, 0.0, 0.02) is None
    env = make_training_env(ENV_ID, {}, None, False)
    observation, _ = env.reset(seed=VALIDATION_SEED)
    # One state, labelled +0.5 on every joint in half of its copies and -0.5 in the other half: least squares fits
    # the labels' mean under the weights, 0 alike and (9 x 0.5 - 0.5) / 10 = 0.4 with weights 9 and 1.
    observations = {key: np.repeat(value[None], 256, axis=0) for key, value in observation.items()}
    actions = np.where(np.arange(256)[:, None] < 128, 0.5, -0.5).astype(np.float32) * np.ones((1, 15), np.float32)
    for pair_weights, expected in ((None, 0.0), (np.where(np.arange(256) < 128, 9.0, 1.0).astype(np.float32), 0.4)):
        model = _new_model(env, ImitationConfig(10, 10, 0, 1, policy_kwargs=SMALL_NET), 0)
        optimizer = torch.optim.Adam(model.policy.parameters(), lr=1e-2)
        fit(model, optimizer, observations, actions, 60, 64, 0, weights=pair_weights)
        predicted, _ = model.predict(observation, deterministic=True)
        np.testing.assert_allclose(predicted, expected, atol=0.03)
    with pytest.raises(ValueError, match=r"weights must give one weight per pair: 3 weights for 256 pairs"):
        fit(model, optimizer, observations, actions, 1, 64, 0, weights=np.ones(3, np.float32))
    with pytest.raises(
        ValueError, match=r"proximity_weight 1\.0 needs the damper loss's stored gaps: safety_weight must be > 0, got 0\.0"
    ):
        ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "proximity_weight": 1}, "bc")
    with pytest.raises(ValueError, match=r"proximity_distance must be a finite number > 0 \[m\], got 0\.0"):
        ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "safety_weight": 1, "proximity_distance": 0}, "bc")
    with pytest.raises(ValueError, match=r"proximity_weight must be a finite number >= 0, got -1\.0"):
        ImitationConfig.from_entry({"n_timesteps": 10, "epochs": 1, "safety_weight": 1, "proximity_weight": -1}, "bc")
    env.close()


def test_bc_takes_its_whole_budget_at_once_and_cannot_be_extended(tmp_path: Path) -> None:
    config = write_config(tmp_path, "bc", n_timesteps=200, epochs=1)
    spec = ImitationSpec("bc", ENV_ID, 0, tmp_path / "run", steps=400, config=config, eval_episodes=1)
    train_imitation(spec, progress=False)
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())[-1]["timesteps"] >= 400  # --steps, not 200
    with pytest.raises(ValueError, match="holds a run with other steps"):
        train_imitation(ImitationSpec("bc", ENV_ID, 0, tmp_path / "run", steps=800, config=config, eval_episodes=1))


@pytest.mark.slow
def test_bc_fits_the_expert_on_held_out_expert_states(tmp_path: Path) -> None:
    # The bound: the cloned policy explains at least half of the variance of the expert's actions on
    # expert episodes it never trained on (R^2 >= 0.5), i.e. its error is at most 1/sqrt(2) of the
    # error of the best constant action.
    config = write_config(tmp_path, "bc", n_timesteps=20_000)
    out = tmp_path / "bc"
    result = train_imitation(ImitationSpec("bc", ENV_ID, 0, out, config=config, eval_episodes=2), progress=False)
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    dataset = Dataset.load(out / "checkpoint" / "dataset.npz", state["pairs"])
    ids = np.array(dataset.episode_ids)
    heldout = ids < max(1, round(HELDOUT_SHARE * state["demo_episodes"]))
    _, train_actions = dataset.arrays(~heldout)
    _, held_actions = dataset.arrays(heldout)
    constant_mse = float(np.mean((held_actions - train_actions.mean(axis=0)) ** 2))
    rmse = result["final"]["heldout_action_rmse"]
    assert heldout.sum() > 1000
    assert rmse**2 <= 0.5 * constant_mse, f"held-out rmse {rmse:.3f} against a constant's {np.sqrt(constant_mse):.3f}"


@pytest.mark.slow
def test_dagger_improves_on_bc_in_the_same_budget(tmp_path: Path) -> None:
    budget = 20_000
    bc_config = write_config(tmp_path, "bc", n_timesteps=budget)
    dagger_config = write_config(tmp_path, "dagger", n_timesteps=budget, demo_timesteps=8_000, round_timesteps=4_000)
    results = {}
    for algo, config in (("bc", bc_config), ("dagger", dagger_config)):
        out = tmp_path / algo
        train_imitation(ImitationSpec(algo, ENV_ID, 0, out, config=config, eval_episodes=2), progress=False)
        env = make_training_env(ENV_ID, {}, None, False)
        _, model = load_agent(str(out / "model.zip"), env)
        labeller = ControllerPolicy(env, "newton", lookahead=0)
        results[algo] = on_policy_rmse(model, env, labeller, range(VALIDATION_SEED, VALIDATION_SEED + 10))
        env.close()
    # DAgger trains on the states its learner reaches; BC only on the expert's, and errs more off them.
    assert results["dagger"] < results["bc"], results


@pytest.mark.slow
def test_a_killed_dagger_run_resumes_and_keeps_its_finished_rounds(tmp_path: Path) -> None:
    # With the takeover, so that each round's count of the expert's ticks survives the kill too.
    config = write_config(
        tmp_path, "dagger", n_timesteps=3_000, demo_timesteps=1_000, round_timesteps=500, epochs=2, takeover_distance=0.0
    )
    out = tmp_path / "run"
    command = [sys.executable, "-m", "agents.cli", "train", "--algo", "dagger", "--env", ENV_ID, "--config", str(config)]
    command += ["--eval-episodes", "1", "--out", str(out), "--quiet"]
    state = out / "checkpoint" / "state.json"
    saved = kill_when_checkpointed(command, state, lambda checkpoint: checkpoint["rounds"] >= 2, timeout_s=180)
    finished = json.loads((out / "metrics.json").read_text())[: saved["rounds"]]
    assert not (out / "model.zip").exists()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics[: len(finished)] == finished
    assert [record["round"] for record in metrics] == list(range(len(metrics)))
    assert metrics[-1]["timesteps"] >= 3_000 and (out / "model.zip").is_file()
    final = json.loads(state.read_text())
    assert final["pairs"] > saved["pairs"]


def test_standardized_inputs_are_fixed_by_the_first_round_and_saved_with_the_policy(tmp_path: Path) -> None:
    import torch

    net = "dict(features_extractor_class=StandardizedExtractor, net_arch=dict(pi=[16], vf=[16]), log_std_init=-2.0)"
    config = write_config(tmp_path, "bc", n_timesteps=400, epochs=1, policy_kwargs=net)
    out = tmp_path / "run"
    train_imitation(ImitationSpec("bc", ENV_ID, 0, out, config=config, eval_episodes=1), progress=False)
    state = json.loads((out / "checkpoint" / "state.json").read_text())
    dataset = Dataset.load(out / "checkpoint" / "dataset.npz", state["pairs"])
    heldout = np.array(dataset.episode_ids) < max(1, round(HELDOUT_SHARE * state["demo_episodes"]))
    observations, _ = dataset.arrays(~heldout)
    env = make_training_env(ENV_ID, {}, None, False)
    _, model = load_agent(str(out / "model.zip"), env)
    extractor = model.policy.features_extractor
    flat = np.concatenate([observations[key].reshape(len(observations[key]), -1) for key in sorted(observations)], axis=1)
    np.testing.assert_allclose(extractor.mean.numpy(), flat.mean(axis=0), rtol=1e-4, atol=1e-6)
    features = extractor(model.policy.obs_to_tensor({k: v[:64] for k, v in observations.items()})[0])
    assert torch.all(torch.isfinite(features)) and float(features.abs().mean()) < 3.0
    env.close()
