"""Shipping a trained agent: its zip, its agent card and a model card, under ``agents/pretrained/NAME/``.

``newtonpf package --run DIR --name NAME --eval EVAL.json`` copies a run's model
(``best_model.zip`` by default) and ``agent.json`` and writes

* ``card.json``: the run's command, seed, steps and wall time, the library versions,
  the test-seed figures of ``EVAL.json`` (``newtonpf eval --agent DIR/best_model.zip
  --json EVAL.json``), and the outcome of each of the first :data:`CHECK_EPISODES` of
  those test scenes, which the slow test ``tests/test_pretrained.py`` checks the
  shipped agent still reaches, episode by episode;
* ``MODEL_CARD.md``: the same for people.

``newtonpf eval --agent pretrained:NAME`` then loads it.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from agents.evaluation import format_rate, safety_filter_setting
from agents.loading import AGENT_CARD, PRETRAINED_DIR
from agents.reselection import RESELECTED_MODEL, RESELECTION_JSON
from agents.seeds import member_seeds
from agents.side_by_side import MEMBERS_DIR
from agents.training import validation_score
from agents.zoo_config import CONFIG_DIR, config_path, read_entry

#: Test episodes whose outcomes a shipped agent must still reach (its card records each one).
CHECK_EPISODES = 40
#: How many of those episodes may end otherwise on another machine: float rounding can flip a close call.
CHECK_TOLERANCE = 2
#: One letter per episode in a card's check: a success, a collision, or neither (a safe timeout).
OUTCOME_CODES = {"success": "S", "collision": "C", "neither": "T"}
#: Largest size of a shipped model [bytes]: the repository keeps no file over 5 MB.
MAX_MODEL_BYTES = 5 * 1024 * 1024


def _portable_command(argv: list[str] | None, name: str, config: dict[str, Any] | None = None) -> str | None:
    """The run's ``newtonpf`` command as anyone can rerun it from this repository.

    Its ``--out`` (a path on the machine that trained it) becomes ``runs/NAME``. A ``--config`` outside the
    repository becomes the shipped file in ``agents/configs/`` that holds the same hyperparameters for the run's env
    (the run's ``config``: its ``config.json``), and goes away if that is the algorithm's default file.
    """
    if not argv:
        return None
    # argparse takes --out=PATH as --out PATH: split them so that both forms are rewritten.
    words = ["newtonpf", *(part for word in argv[1:] for part in (word.split("=", 1) if word.startswith("--") else [word]))]
    for index, word in enumerate(words[:-1]):
        if word == "--out":
            words[index + 1] = f"runs/{name}"
    if config is not None and "--config" in words[:-1]:
        index = words.index("--config")
        shipped = _shipped_config(config)
        if shipped is not None:
            default = shipped == config_path(str(config.get("algo"))).resolve()
            root = CONFIG_DIR.resolve().parents[1]
            words[index : index + 2] = [] if default else ["--config", str(shipped.relative_to(root))]
    return " ".join(words)


def _shipped_config(config: dict[str, Any]) -> Path | None:
    """The file of ``agents/configs/`` whose entry for the run's env equals the run's hyperparameters, if any."""
    wanted = json.loads(json.dumps(config.get("hyperparams"), default=str))
    for path in sorted(CONFIG_DIR.glob("*.yml")):
        try:
            entry = read_entry(path, str(config.get("env_id")))
        except ValueError:
            continue
        if json.loads(json.dumps(entry, default=str)) == wanted:
            return path.resolve()
    return None


def _chosen_at(run: Path, model: str) -> str:
    """For a best-validation or reselected model, the env steps of the checkpoint and what chose it.

    A best-validation model's steps come from ``metrics.json``, a reselected one's from ``reselection.json``
    (``newtonpf reselect``, :mod:`agents.reselection`).
    """
    if model == RESELECTED_MODEL:
        reselection = run / RESELECTION_JSON
        if not reselection.is_file():
            return ""
        document = json.loads(reselection.read_text())
        # The candidates scored, not the --top asked for: a run that kept fewer checkpoints had fewer to choose from.
        return (
            f"; the shipped model is the checkpoint `newtonpf reselect` chose, at {int(document['chosen']):,} steps: the"
            f" best of the run's top {len(document['candidates'])} validated checkpoints on {document['episodes']} further"
            " validation scenes"
        )
    metrics = run / "metrics.json"
    if model != "best_model.zip" or not metrics.is_file():
        return ""
    documents = json.loads(metrics.read_text())
    if documents and "members" in documents[-1] and all("timesteps" in m for m in documents[-1]["members"]):
        # An imitation ensemble's last record is its best model's, the ensemble of its members' best models.
        steps = " and ".join(f"{int(m['timesteps']):,}" for m in documents[-1]["members"])
        return f"; the shipped model is the ensemble of each member's best validation checkpoint, at {steps} steps"
    records = [r for r in documents if {"success_rate", "collision_rate", "timesteps"} <= set(r)]
    if not records:
        return ""
    # The first record with the best (success, fewest collisions): the trainers keep the first best.
    best = max(records, key=validation_score)
    return f"; the shipped model is its best validation checkpoint, at {int(best['timesteps']):,} steps"


def _steps_done(run: Path) -> int | None:
    """The env steps of the run's last checkpoint (SB3 runs count ``timesteps``, imitation runs ``steps``)."""
    state = run / "checkpoint" / "state.json"
    if not state.is_file():
        return None
    document = json.loads(state.read_text())
    done = document.get("timesteps", document.get("steps"))
    return int(done) if done is not None else None


def _run_wall_time(run: Path) -> float | None:
    state = run / "checkpoint" / "state.json"
    if state.is_file():
        return float(json.loads(state.read_text())["wall_s"])
    metrics = run / "metrics.json"
    if metrics.is_file():
        records = json.loads(metrics.read_text())
        return float(records[-1]["wall_s"]) if records else None
    return None


def episode_outcomes(per_episode: list[dict[str, Any]]) -> str:
    """The episodes' outcomes as one letter each (:data:`OUTCOME_CODES`), e.g. ``"TTSC"``.

    Args:
        per_episode: The ``per_episode`` records of an evaluation summary, in seed order.
    """
    return "".join(
        OUTCOME_CODES["success" if e["success"] else "collision" if e["collision"] else "neither"] for e in per_episode
    )


def check_figures(per_episode: list[dict[str, Any]], seed: int) -> dict[str, Any]:
    """A card's ``check``: the outcomes of the first :data:`CHECK_EPISODES` test episodes and their rates.

    A rate alone lets an agent reach other scenes, or trade successes for crashes, within its tolerance; the
    outcomes say which scenes it reached and which it hit, so the slow test can hold it to them one by one (and an
    agent that reached any of them to reaching one still).
    """
    episodes = per_episode[:CHECK_EPISODES]
    return {
        "episodes": len(episodes),
        "seed": seed,
        "success_rate": sum(bool(e["success"]) for e in episodes) / len(episodes),
        "collision_rate": sum(bool(e["collision"]) for e in episodes) / len(episodes),
        "outcomes": episode_outcomes(episodes),
    }


def package_agent(
    run: Path, name: str, evaluation: Path, model: str = "best_model.zip", destination: Path = PRETRAINED_DIR, note: str = ""
) -> Path:
    """Copy the run's ``model`` into ``destination/name`` with its agent card and model cards; the folder.

    Raises:
        ValueError: If the run lacks the model, its config or agent card, the evaluation is not
            of this agent or not behind the safety filter it trained behind, or the model exceeds
            :data:`MAX_MODEL_BYTES`.
    """
    config_file, card_file, model_file = run / "config.json", run / AGENT_CARD, run / model
    for path in (config_file, card_file, model_file, evaluation):
        if not path.is_file():
            raise ValueError(f"{path} is missing")
    if model_file.stat().st_size > MAX_MODEL_BYTES:
        raise ValueError(f"{model_file} is {model_file.stat().st_size / 2**20:.1f} MB, over the 5 MB a shipped agent may take")
    config = json.loads(config_file.read_text())
    summary: dict[str, Any] = json.loads(evaluation.read_text())
    if not str(summary.get("controller", "")).startswith("agent:") or summary.get("env_id") != config["env_id"]:
        raise ValueError(f"{evaluation} is not an evaluation of an agent on {config['env_id']}")
    # The card's setting is both how its figures were made and the filter `newtonpf compare` scores it behind.
    trained = safety_filter_setting(config.get("safety_filter", False))
    tested = safety_filter_setting(summary.get("safety_filter", False))
    if tested != trained:
        raise ValueError(
            f"{evaluation} scored the agent with safety_filter {tested!r}, but it trained with {trained!r}; "
            "score it behind the filter it trained behind"
        )
    folder = destination / name
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(model_file, folder / "model.zip")
    shutil.copyfile(card_file, folder / AGENT_CARD)
    # An extended run's last command (its larger --steps) trains the whole budget from scratch.
    extensions = config.get("extended", [])
    argv = extensions[-1]["command"] if extensions else config.get("command")
    card = {
        "name": name,
        "algo": config["algo"],
        "env_id": config["env_id"],
        "seed": config["seed"],
        "command": _portable_command(argv, name, config),
        "budget": _budget(config, run) + _chosen_at(run, model),
        "wall_s": _run_wall_time(run),
        "safety_filter": safety_filter_setting(summary.get("safety_filter", False)),
        "versions": config.get("versions"),
        "test": {
            "seed": summary["seed"],
            "episodes": summary["episodes"],
            "success_rate": summary["success_rate"],
            "success_ci95": summary["success_ci95"],
            "collision_rate": summary["collision_rate"],
            "collision_ci95": summary["collision_ci95"],
            "min_clearance_p10": summary["min_clearance"]["p10"],
            "mean_steps": summary["mean_steps"],
            "step_time_us": summary["step_time_us"],
            "first_step_time_ms": summary.get("first_step_time_ms"),
        },
        "note": note,
        "check": check_figures(summary["per_episode"], summary["seed"]),
    }
    (folder / "card.json").write_text(json.dumps(card, indent=2) + "\n")
    (folder / "MODEL_CARD.md").write_text(model_card_markdown(card))
    return folder


def _first_action(test: dict[str, Any]) -> str:
    first = test.get("first_step_time_ms")
    if not first:
        return ""
    return f"Its first action of an episode takes a median of {first['median']:.1f} ms (p95 {first['p95']:.1f} ms)."


def _budget(config: dict[str, Any], run: Path) -> str:
    hyper = config.get("hyperparams", {})
    members = int(hyper.get("ensemble", 1))
    member_list = member_seeds(int(config["seed"]), members)
    seeds = ", ".join(str(seed) for seed in member_list)
    if config.get("steps") is not None and members > 1:
        budget = f"an ensemble of {members} learners (seeds {seeds}) trained side by side, {config['steps']:,} env steps each"
        reached = [_steps_done(run / MEMBERS_DIR / f"seed_{seed}") for seed in member_list]
        if any(steps is None or steps < config["steps"] for steps in reached):
            budget += f" (stopped at {' and '.join('0' if steps is None else f'{steps:,}' for steps in reached)})"
        return budget
    if config.get("steps") is not None:
        done = _steps_done(run)
        if done is not None and done < config["steps"]:
            return f"{done:,} of the run's {config['steps']:,} env steps (it was stopped there)"
        return f"{config['steps']:,} env steps"
    routes = f"the direct route and {hyper.get('n_candidates')} waypoints"
    scenes = f"{hyper.get('n_scenes', 0):,} training scenes, each with {routes} run in the model"
    if members == 1:
        return scenes
    return f"an ensemble of {members} scorers (seeds {seeds}) trained side by side, each on its own {scenes}"


def filter_flag(setting: bool | str) -> str:
    """The ``newtonpf eval`` flag of a card's safety-filter setting (:func:`~agents.evaluation.safety_filter_setting`)."""
    return {False: "", True: " --safety-filter", "project": " --safety-filter project"}[safety_filter_setting(setting)]


def filter_name(setting: bool | str) -> str:
    """How a model card names a safety-filter setting."""
    return {False: "off", True: "on", "project": "on, projecting"}[safety_filter_setting(setting)]


def model_card_markdown(card: dict[str, Any]) -> str:
    """The model card of ``card`` (``card.json``'s document) for people."""
    test = card["test"]
    clearance = test["min_clearance_p10"]
    wall = card["wall_s"]
    lines = [
        f"# {card['name']}",
        "",
        f"`{card['algo']}` on `{card['env_id']}`, seed {card['seed']}.",
        "",
        "## Retrain",
        "",
        "```bash",
        str(card["command"]),
        "```",
        "",
        f"{card['budget']}; {wall / 60:.0f} min of wall time on the 2-core CI machine." if wall else card["budget"],
        "",
        "## Test figures",
        "",
        f"`newtonpf eval --env {card['env_id']} --agent pretrained:{card['name']} --episodes {test['episodes']}"
        f"{filter_flag(card['safety_filter'])}` "
        f"(test seeds from {test['seed']:,}; safety filter {filter_name(card['safety_filter'])}):",
        "",
        "| success | collisions | p10 episode-min clearance | mean steps | decision time per action (median / p95) |",
        "|---|---|---|---|---|",
        f"| {format_rate(test['success_rate'], test['success_ci95'])} "
        f"| {format_rate(test['collision_rate'], test['collision_ci95'])} "
        f"| {'-' if clearance is None else f'{1000 * clearance:.1f} mm'} | {test['mean_steps']:.0f} "
        f"| {test['step_time_us']['median']:.0f} / {test['step_time_us']['p95']:.0f} us |",
        "",
        _first_action(test),
        "",
        card.get("note", ""),
        "",
        f"On the first {card['check']['episodes']} of those scenes it succeeds in {100 * card['check']['success_rate']:.1f} % "
        f"and collides in {100 * card['check']['collision_rate']:.1f} %; `tests/test_pretrained.py` checks that it still "
        f"ends each of them as it did then (S success, C collision, T neither: `{card['check']['outcomes']}`), "
        f"all but at most {CHECK_TOLERANCE}.",
        "",
    ]
    return "\n".join(lines)
