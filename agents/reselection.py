"""``newtonpf reselect``: choose a run's checkpoint again, on more validation scenes than it was trained with.

While it trains, a run scores each checkpoint on ``eval_episodes`` validation scenes (50 by default) and keeps the
best as ``best_model.zip``. Its figure there is the best of some 20 noisy rates, so it overstates the model (the
winner's curse): the validation bests of 54 to 64 % of five ``ppo_ee_goal`` seeds became 41.6 to 53.8 % on the test
scenes. Re-scoring the ``top`` checkpoints on ``episodes`` further validation scenes ranks them on a rate some
:math:`\\sqrt{\\text{episodes} / \\text{eval\\_episodes}}` times less noisy.

The new scenes are validation seeds ``VALIDATION_SEED + eval_episodes + i``, ``i < episodes``: disjoint from the
ones that ranked the checkpoints in the first place (re-using those would carry their luck into the choice), and
from the test seeds. The run must have kept its checkpoints (``newtonpf train --keep-checkpoints``).

A run's folder gains::

    OUT/reselection.json        every candidate's record on the new scenes, and the chosen one
    OUT/reselected_model.zip    the chosen checkpoint (a copy of OUT/validated/model_<steps>.zip)

Each candidate's record is written as soon as it is scored, so an interrupted reselection reruns only what it had
not finished; a rerun with other ``episodes`` scores every candidate again.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

from agents.loading import load_agent
from agents.seeds import TEST_SEED, VALIDATION_END, VALIDATION_SEED
from agents.training import make_training_env, validated_path, validation_record
from agents.zoo_config import resolve
from controllers._validation import check_positive_int

#: What a reselection writes in the run's folder.
RESELECTION_JSON = "reselection.json"
RESELECTED_MODEL = "reselected_model.zip"


def _rank(record: dict[str, Any]) -> tuple[float, float, int]:
    return (record["success_rate"], -record["collision_rate"], record["timesteps"])


def _write_json(path: Path, document: Any) -> None:
    partial = path.with_suffix(path.suffix + ".partial")
    partial.write_text(json.dumps(document, indent=2) + "\n")
    os.replace(partial, path)


def candidates(run: Path, top: int) -> list[dict[str, Any]]:
    """The ``top`` validation records of ``run`` whose model was kept, best first.

    Ranked as training ranks them, by success and then fewer collisions; a tie goes to the later checkpoint, trained
    longer (where ``best_model.zip`` keeps the earlier). The choice among them on the new scenes ranks the same way.

    Raises:
        ValueError: If ``run`` is not a run's folder or kept none of its validated models.
    """
    check_positive_int("top", top)
    metrics_path = run / "metrics.json"
    if not (run / "config.json").is_file() or not metrics_path.is_file():
        raise ValueError(f"{str(run)!r} is not a newtonpf train folder (no config.json and metrics.json)")
    metrics: list[dict[str, Any]] = json.loads(metrics_path.read_text())
    # By steps: a file holds the last model validated at its steps.
    by_steps = {record["timesteps"]: record for record in metrics}
    kept = [record for record in by_steps.values() if validated_path(run, record["timesteps"]).is_file()]
    if not kept:
        raise ValueError(f"{str(run)!r} kept none of its {len(metrics)} validated models; train it with --keep-checkpoints")
    return sorted(kept, key=_rank, reverse=True)[:top]


def reselect(run: Path, episodes: int = 300, top: int = 5, progress: bool = True) -> dict[str, Any]:
    """Score ``run``'s ``top`` checkpoints on ``episodes`` new validation scenes and keep the best.

    Args:
        run: A ``newtonpf train --keep-checkpoints`` folder (RL; SB3's algorithms).
        episodes: New validation scenes per candidate, at least 1.
        top: Candidates, the best of the run's own validation; at least 1.
        progress: Show a progress bar over every candidate's episodes.

    Returns:
        The document of ``reselection.json``: ``first_seed``, ``episodes``, ``candidates`` (each with its
        ``timesteps``, its ``training_validation`` record and its ``reselection`` record on the new scenes)
        and ``chosen``, the ``timesteps`` of the copied model.

    Raises:
        ValueError: For a bad ``episodes`` or ``top``, a folder without kept checkpoints, or new scenes that would
            run past the validation seeds.
    """
    check_positive_int("episodes", episodes)
    chosen_from = candidates(run, top)
    config = json.loads((run / "config.json").read_text())
    first_seed = VALIDATION_SEED + int(config["eval_episodes"])
    if first_seed + episodes > VALIDATION_END:
        raise ValueError(
            f"episodes must be at most {VALIDATION_END - first_seed:,}, so that the scenes stay validation seeds "
            f"(below {VALIDATION_END:,}; the test seeds start at {TEST_SEED:,}), got {episodes:,}"
        )
    out_path = run / RESELECTION_JSON
    done: dict[int, dict[str, Any]] = {}
    if out_path.is_file():
        previous = json.loads(out_path.read_text())
        if previous["first_seed"] == first_seed and previous["episodes"] == episodes:
            done = {entry["timesteps"]: entry for entry in previous["candidates"]}
    document: dict[str, Any] = {"first_seed": first_seed, "episodes": episodes, "candidates": [], "chosen": None}
    hyper = resolve(config["hyperparams"])
    env = make_training_env(config["env_id"], hyper.env_kwargs, hyper.env_wrapper, bool(config["safety_filter"]))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        todo = sum(record["timesteps"] not in done for record in chosen_from)
        bar = tqdm(total=todo * episodes, desc=f"reselect {run.name}", unit="episode")
    try:
        for record in chosen_from:
            steps = record["timesteps"]
            if steps not in done:
                _, model = load_agent(str(validated_path(run, steps)), env)
                update = None if bar is None else bar.update
                scored = validation_record(env, model, episodes, first_seed, update)
                done[steps] = {"timesteps": steps, "training_validation": record, "reselection": scored}
            document["candidates"].append(done[steps])
            _write_json(out_path, document)
    finally:
        env.close()
        if bar is not None:
            bar.close()
    best = max(document["candidates"], key=lambda entry: _rank({"timesteps": entry["timesteps"], **entry["reselection"]}))
    document["chosen"] = best["timesteps"]
    partial = run / (RESELECTED_MODEL + ".partial")
    shutil.copyfile(validated_path(run, best["timesteps"]), partial)
    os.replace(partial, run / RESELECTED_MODEL)
    _write_json(out_path, document)
    return document


def format_reselection(document: dict[str, Any]) -> str:
    """A Markdown table of the candidates: steps, their training validation and the new scenes' figures."""
    n = document["candidates"][0]["training_validation"]["episodes"] if document["candidates"] else 0
    lines = [
        f"| steps | validation ({n} scenes) | new validation ({document['episodes']} scenes from seed "
        f"{document['first_seed']:,}) | collisions | chosen |",
        "|---|---|---|---|---|",
    ]
    for entry in document["candidates"]:
        old, new = entry["training_validation"], entry["reselection"]
        low, high = new["success_ci95"]
        lines.append(
            f"| {entry['timesteps']:,} | {100 * old['success_rate']:.1f}% | {100 * new['success_rate']:.1f}% "
            f"[{100 * low:.1f}, {100 * high:.1f}] | {100 * new['collision_rate']:.1f}% | "
            f"{'yes' if entry['timesteps'] == document['chosen'] else ''} |"
        )
    return "\n".join(lines)
