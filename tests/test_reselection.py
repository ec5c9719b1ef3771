"""``newtonpf train --keep-checkpoints`` and ``newtonpf reselect``: the checkpoint chosen again on new validation scenes."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_training import tiny_config

import agents.reselection as reselection
from agents.cli import main
from agents.loading import AGENT_CARD, load_agent
from agents.reselection import RESELECTED_MODEL, RESELECTION_JSON, kept_checkpoints, reselect
from agents.seeds import VALIDATION_END, VALIDATION_SEED
from agents.training import RunSpec, make_training_env, train, validated_path, validation_record
from agents.zoo_config import resolve

ENV_ID = "NewtonPF/PlanarReachEasy-v1"


def tiny_run(tmp_path: Path, name: str, keep: bool = True) -> Path:
    out = tmp_path / name
    config = tiny_config(tmp_path, "ppo", ENV_ID)
    spec = RunSpec("ppo", ENV_ID, 0, out, config=config, steps=256, eval_freq=64, eval_episodes=1, keep_checkpoints=keep)
    train(spec, progress=False)
    return out


@pytest.fixture(scope="module")
def kept_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_run(tmp_path_factory.mktemp("reselection"), "kept")


def test_keeping_checkpoints_keeps_every_validated_model_and_changes_no_step_of_training(tmp_path: Path) -> None:
    kept, plain = tiny_run(tmp_path, "kept"), tiny_run(tmp_path, "plain", keep=False)
    metrics = json.loads((kept / "metrics.json").read_text())
    assert [record["timesteps"] for record in metrics] == [64, 128, 192, 256]
    assert all(validated_path(kept, record["timesteps"]).is_file() for record in metrics)
    assert not (plain / "validated").exists()
    for record in metrics:
        _, model = load_agent(str(validated_path(kept, record["timesteps"])))
        assert model.num_timesteps == record["timesteps"]
    without_wall = [{k: v for k, v in r.items() if k != "wall_s"} for r in metrics]
    plain_metrics = json.loads((plain / "metrics.json").read_text())
    assert without_wall == [{k: v for k, v in r.items() if k != "wall_s"} for r in plain_metrics]
    _, last_kept = load_agent(str(kept / "model.zip"))
    _, last_plain = load_agent(str(plain / "model.zip"))
    for a, b in zip(last_kept.policy.parameters(), last_plain.policy.parameters(), strict=True):
        assert np.array_equal(a.detach().numpy(), b.detach().numpy())


def test_reselect_scores_the_kept_models_on_the_next_validation_scenes(
    kept_run: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["reselect", "--run", str(kept_run), "--episodes", "2", "--top", "2", "--quiet"]) == 0
    assert "The best 2 of 4 kept models (4 validated)." in capsys.readouterr().out
    document = json.loads((kept_run / RESELECTION_JSON).read_text())
    metrics = json.loads((kept_run / "metrics.json").read_text())
    assert [entry["timesteps"] for entry in document["candidates"]] == [r["timesteps"] for r in kept_checkpoints(kept_run)[0][:2]]
    # After the one scene the run validated on, so that its luck does not carry into the choice.
    assert document["first_seed"] == VALIDATION_SEED + 1 and document["episodes"] == 2
    config = json.loads((kept_run / "config.json").read_text())
    hyper = resolve(config["hyperparams"])
    env = make_training_env(ENV_ID, hyper.env_kwargs, hyper.env_wrapper, config["safety_filter"])
    for entry in document["candidates"]:
        _, model = load_agent(str(validated_path(kept_run, entry["timesteps"])), env)
        assert entry["reselection"] == validation_record(env, model, 2, VALIDATION_SEED + 1)
        assert entry["training_validation"] == next(r for r in metrics if r["timesteps"] == entry["timesteps"])
    env.close()
    chosen = validated_path(kept_run, document["chosen"]).read_bytes()
    assert (kept_run / RESELECTED_MODEL).read_bytes() == chosen
    # newtonpf eval finds the run's env beside a kept model, as beside the run's own zips.
    assert (kept_run / "validated" / AGENT_CARD).read_text() == (kept_run / AGENT_CARD).read_text()


def write_run(folder: Path, records: list[tuple[int, float, float]], kept: list[int]) -> Path:
    """A run's folder by hand: (steps, success, collisions) per validation, and the steps whose model was kept."""
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps({"eval_episodes": 50}))
    metrics = [{"timesteps": t, "success_rate": s, "collision_rate": c} for t, s, c in records]
    (folder / "metrics.json").write_text(json.dumps(metrics))
    for steps in kept:
        validated_path(folder, steps).parent.mkdir(exist_ok=True)
        validated_path(folder, steps).write_bytes(b"")
    return folder


def test_kept_checkpoints_rank_by_success_then_collisions_then_the_later(tmp_path: Path) -> None:
    records = [(100, 0.4, 0.1), (200, 0.5, 0.2), (300, 0.5, 0.0), (400, 0.4, 0.1), (500, 0.9, 0.0), (600, 0.6, 0.0)]
    # 500 is the best but was not kept; 600 was validated twice, and its file holds the second model.
    run = write_run(tmp_path / "run", [*records, (600, 0.3, 0.0)], kept=[100, 200, 300, 400, 600])
    ranked, validated = kept_checkpoints(run)
    assert [r["timesteps"] for r in ranked] == [300, 200, 400, 100, 600] and validated == 6
    assert ranked[-1]["success_rate"] == 0.3


def fake_scores(rates: dict[int, float], calls: list[int], fail_at: int | None = None) -> Any:
    def score(env: Any, model: Any, episodes: int, first_seed: int, on_episode: Any = None) -> dict[str, Any]:
        steps = int(model.num_timesteps)
        if steps == fail_at:
            raise KeyboardInterrupt
        calls.append(steps)
        return {"episodes": episodes, "success_rate": rates[steps], "success_ci95": [0.0, 1.0], "collision_rate": 0.0}

    return score


def test_reselect_chooses_on_the_new_scenes_and_a_rerun_scores_only_what_it_had_not(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    run = tiny_run(tmp_path, "kept")
    order = [entry["timesteps"] for entry in kept_checkpoints(run)[0][:3]]
    # The run's third choice is best on the new scenes.
    rates = {order[0]: 0.2, order[1]: 0.3, order[2]: 0.5}
    calls: list[int] = []
    monkeypatch.setattr(reselection, "validation_record", fake_scores(rates, calls, fail_at=order[2]))
    with pytest.raises(KeyboardInterrupt):
        reselect(run, episodes=7, top=3, progress=False)
    assert not (run / RESELECTION_JSON).exists() and not (run / RESELECTED_MODEL).exists()  # nothing half-made
    monkeypatch.setattr(reselection, "validation_record", fake_scores(rates, calls))
    document = reselect(run, episodes=7, top=3, progress=False)
    assert calls == order  # the first two once, before the interruption; the third after it
    assert document["chosen"] == order[2]
    assert (run / RESELECTED_MODEL).read_bytes() == validated_path(run, order[2]).read_bytes()
    # Other scenes: every candidate again; then the first scenes again: nothing.
    reselect(run, episodes=8, top=3, progress=False)
    assert calls == order + order
    assert reselect(run, episodes=7, top=3, progress=False)["chosen"] == order[2] and calls == order + order
    # A model retrained at the same steps (a resumed run) is scored anew, and only it.
    shutil.copyfile(validated_path(run, order[0]), validated_path(run, order[1]))
    reselect(run, episodes=7, top=3, progress=False)
    assert calls == [*order, *order, order[0]]  # the copy reports the steps it was saved at
    # A tie on the new scenes goes to the later checkpoint.
    tied = {steps: 0.4 for steps in rates}
    monkeypatch.setattr(reselection, "validation_record", fake_scores(tied, []))
    assert reselect(run, episodes=9, top=3, progress=False)["chosen"] == max(order)


def test_reselect_refuses_bad_input_by_name(kept_run: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"top must be an integer >= 1, got 0"):
        reselect(kept_run, top=0)
    with pytest.raises(ValueError, match=r"episodes must be an integer >= 1, got 0"):
        reselect(kept_run, episodes=0)
    most = VALIDATION_END - VALIDATION_SEED - 1
    with pytest.raises(ValueError, match=rf"episodes must be at most {most:,}, .* got {most + 1:,}"):
        reselect(kept_run, episodes=most + 1)
    with pytest.raises(ValueError, match="is not a newtonpf train folder"):
        reselect(tmp_path)
    plain = tiny_run(tmp_path, "plain", keep=False)
    with pytest.raises(ValueError, match=r"kept none of its 4 validated models; train it \(RL only\) with --keep-checkpoints"):
        reselect(plain)
