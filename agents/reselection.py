"""``newtonpf reselect``: choose a run's checkpoint again, on more validation scenes than it was trained with.

While it trains, a run scores each checkpoint on ``eval_episodes`` validation scenes (50 by default) and keeps the
best as ``best_model.zip``. Its figure there is the best of some 20 noisy rates, so it overstates the model (the
winner's curse): the validation bests of 56 to 64 % of five ``ppo_ee_goal`` seeds became 41.6 to 53.8 % on the test
scenes. Re-scoring the ``top`` checkpoints on ``episodes`` further validation scenes ranks them on a rate some
:math:`\\sqrt{\\text{episodes} / \\text{eval\\_episodes}}` times less noisy.

The new scenes are validation seeds ``VALIDATION_SEED + eval_episodes + i``, ``i < episodes``: disjoint from the
ones that ranked the checkpoints in the first place (re-using those would carry their luck into the choice), and
from the test seeds. The run must have kept its checkpoints (``newtonpf train --keep-checkpoints``, RL only).

A run's folder gains::

    OUT/reselection.json          the last reselection: every candidate's records, and the chosen one
    OUT/reselected_model.zip      the chosen checkpoint (a copy of OUT/validated/model_<steps>.zip)
    OUT/reselection_scores.json   every score made here, by scenes, steps and the model file's SHA-256

A reselection removes the first two when it starts and writes them when it ends, the JSON last, so that they always
describe each other. Each score goes to ``reselection_scores.json`` as soon as it is made, so an interrupted
reselection reruns only what it had not finished, and any rerun reuses the scores of the same scenes and the same
model file (a model retrained at the same steps, as a resumed run may, is scored anew).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any

from agents.loading import load_agent
from agents.seeds import TEST_SEED, VALIDATION_END, VALIDATION_SEED
from agents.training import _write_json, make_training_env, validated_path, validation_record, validation_score
from agents.zoo_config import resolve
from controllers._validation import check_positive_int

#: What a reselection writes in the run's folder.
RESELECTION_JSON = "reselection.json"
RESELECTED_MODEL = "reselected_model.zip"
#: Every candidate's score ever made in the folder, with its scenes and its model's hash, reused by a rerun.
SCORES_JSON = "reselection_scores.json"


def _rank(record: dict[str, Any]) -> tuple[float, float, int]:
    return (*validation_score(record), record["timesteps"])


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def kept_checkpoints(run: Path) -> tuple[list[dict[str, Any]], int]:
    """The validation records of ``run`` whose model was kept, best first, and how many models it validated.

    Ranked as training ranks them (:func:`~agents.training.validation_score`: success, then fewer collisions); a
    tie goes to the later checkpoint, trained longer (where ``best_model.zip`` keeps the earlier). The choice among
    them on the new scenes ranks the same way.

    Raises:
        ValueError: If ``run`` is not a run's folder or kept none of its validated models.
    """
    metrics_path = run / "metrics.json"
    if not (run / "config.json").is_file() or not metrics_path.is_file():
        raise ValueError(f"{str(run)!r} is not a newtonpf train folder (no config.json and metrics.json)")
    metrics: list[dict[str, Any]] = json.loads(metrics_path.read_text())
    # By steps: a file holds the last model validated at its steps.
    by_steps = {record["timesteps"]: record for record in metrics}
    kept = [record for record in by_steps.values() if validated_path(run, record["timesteps"]).is_file()]
    if not kept:
        raise ValueError(
            f"{str(run)!r} kept none of its {len(by_steps)} validated models; train it (RL only) with --keep-checkpoints"
        )
    return sorted(kept, key=_rank, reverse=True), len(by_steps)


def reselect(run: Path, episodes: int = 300, top: int = 5, progress: bool = True) -> dict[str, Any]:
    """Score ``run``'s ``top`` checkpoints on ``episodes`` new validation scenes and keep the best.

    Args:
        run: A ``newtonpf train --keep-checkpoints`` folder (RL; SB3's algorithms).
        episodes: New validation scenes per candidate, at least 1.
        top: Candidates, the best of the run's own validation; at least 1 (fewer if fewer were kept).
        progress: Show a progress bar over every candidate's episodes.

    Returns:
        The document of ``reselection.json``: ``first_seed``, ``episodes``, ``top``, ``validated`` and ``kept``
        (the run's validated models, and how many of them were kept), ``candidates`` (each with its
        ``timesteps``, the ``sha256`` of its zip, its ``training_validation`` record and its ``reselection``
        record on the new scenes) and ``chosen``, the ``timesteps`` of the copied model.

    Raises:
        ValueError: For a bad ``episodes`` or ``top``, a folder without kept checkpoints, or new scenes that would
            run past the validation seeds.
    """
    check_positive_int("episodes", episodes)
    check_positive_int("top", top)
    ranked, validated = kept_checkpoints(run)
    chosen_from = ranked[:top]
    config = json.loads((run / "config.json").read_text())
    first_seed = int(config.get("validation_seed", VALIDATION_SEED)) + int(config["eval_episodes"])
    if first_seed + episodes > VALIDATION_END:
        raise ValueError(
            f"episodes must be at most {VALIDATION_END - first_seed:,}, so that the scenes stay validation seeds "
            f"(below {VALIDATION_END:,}; the test seeds start at {TEST_SEED:,}), got {episodes:,}"
        )
    scores_path = run / SCORES_JSON
    scores: list[dict[str, Any]] = json.loads(scores_path.read_text()) if scores_path.is_file() else []
    digests = {record["timesteps"]: _sha256(validated_path(run, record["timesteps"])) for record in chosen_from}

    def cached(steps: int) -> dict[str, Any] | None:
        # The same scenes and the same model file: a model retrained at these steps (a resumed run) is scored anew.
        key = (first_seed, episodes, steps, digests[steps])
        return next((s for s in scores if (s["first_seed"], s["episodes"], s["timesteps"], s["sha256"]) == key), None)

    # Until this reselection ends, neither file may describe another one.
    (run / RESELECTION_JSON).unlink(missing_ok=True)
    (run / RESELECTED_MODEL).unlink(missing_ok=True)
    hyper = resolve(config["hyperparams"])
    env = make_training_env(config["env_id"], hyper.env_kwargs, hyper.env_wrapper, config["safety_filter"])
    bar = None
    if progress:
        from tqdm.auto import tqdm

        todo = sum(cached(record["timesteps"]) is None for record in chosen_from)
        bar = tqdm(total=todo * episodes, desc=f"reselect {run.name}", unit="episode")
    document: dict[str, Any] = {
        "first_seed": first_seed,
        "episodes": episodes,
        "top": top,
        "validated": validated,
        "kept": len(ranked),
        "candidates": [],
        "chosen": None,
    }
    try:
        for record in chosen_from:
            steps = record["timesteps"]
            entry = cached(steps)
            if entry is None:
                _, model = load_agent(str(validated_path(run, steps)), env)
                scored = validation_record(env, model, episodes, first_seed, None if bar is None else bar.update)
                entry = {"first_seed": first_seed, "episodes": episodes, "timesteps": steps, "sha256": digests[steps]}
                entry["reselection"] = scored
                scores.append(entry)
                _write_json(scores_path, scores)  # each score as soon as it is made: a rerun starts from here
            document["candidates"].append(
                {"timesteps": steps, "sha256": digests[steps], "training_validation": record, "reselection": entry["reselection"]}
            )
    finally:
        env.close()
        if bar is not None:
            bar.close()
    best = max(document["candidates"], key=lambda entry: _rank({"timesteps": entry["timesteps"], **entry["reselection"]}))
    document["chosen"] = best["timesteps"]
    partial = run / (RESELECTED_MODEL + ".partial")
    shutil.copyfile(validated_path(run, best["timesteps"]), partial)
    os.replace(partial, run / RESELECTED_MODEL)
    _write_json(run / RESELECTION_JSON, document)  # last: it describes the model beside it
    return document


def format_reselection(document: dict[str, Any]) -> str:
    """The candidates as a Markdown table (steps, training's validation, the new scenes' figures), and a line
    that says how many of the run's validated models were kept."""
    n = document["candidates"][0]["training_validation"]["episodes"] if document["candidates"] else 0
    lines = [
        f"| steps | validation ({n} scenes) | new validation ({document['episodes']} scenes from seed "
        f"{document['first_seed']:,}) | collisions there | chosen |",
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
    lines.append(
        f"\nThe best {len(document['candidates'])} of {document['kept']} kept models ({document['validated']} validated)."
    )
    return "\n".join(lines)
