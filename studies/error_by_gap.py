"""Where does an imitation learner err: near the obstacles or away from them? (README, imitation).

    .venv/bin/python studies/error_by_gap.py --run runs/dagger-seed1
    .venv/bin/python studies/error_by_gap.py --run runs/dagger-seed0 --data runs/dagger-seed1

Scores a DAgger run's best validation model (``RUN/best_model.zip``) against the expert's labels on the pairs
that its own data set gained after that model's round: states of training scenes that learners of that run drove
to, which the model was never fitted on. The pairs are binned by the state's smallest link gap (``--bins``, in
metres), and each bin reports its share of the pairs, the root-mean-square action error (the env's [-1, 1] units,
the model's action clipped as SB3 acts it), the labels' own RMS, and the extra closing of the nearest gap that
the error makes in one tick: :math:`r^\\top \\Delta q_{max} (\\hat a - a)` [mm] for that link's gap row
:math:`r` (mean and p90; positive closes the gap faster than the expert would). The run must have stored its
gaps (``safety_weight`` > 0).

With ``--data RUN2`` the model is scored on another run's pairs instead: the states RUN2's learners drove to (its
pairs past its first round, which is the expert's own), so that models of different runs can be compared on the
same states. RUN2 must have RUN's env and observation, and another seed: a run's seed draws its training scenes,
so a run of the same seed drove through the scenes the model was fitted on (independent draws share about 1 % of
their scenes by chance).

The checkpoints are read, never written. A study, not a test: on the 177,764 pairs a 1M-step ``dagger.yml`` run
gained after its best model (seed 1), it took 35 s on one core of the 2-core CI machine; with ``--data``, on the
940,120 learner pairs of a 1M-step run, 48 to 57 s beside other jobs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from agents.imitation import Dataset
from agents.loading import load_agent
from agents.training import make_training_env, validation_score

#: Bin edges of the smallest gap [m]; the last bin is open.
DEFAULT_BINS = (0.0, 0.005, 0.01, 0.02, 0.05, 0.1)
#: States per forward pass.
CHUNK = 5000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="a dagger run's folder (newtonpf train --out)")
    parser.add_argument("--bins", type=float, nargs="+", default=list(DEFAULT_BINS), help="increasing gap edges [m], from 0")
    parser.add_argument("--data", type=Path, default=None, help="score on this run's learner pairs instead (another seed)")
    parser.add_argument("--json", type=Path, default=None, help="also write the table here")
    args = parser.parse_args()
    if args.bins[0] != 0.0 or any(b <= a for a, b in zip(args.bins, args.bins[1:], strict=False)):
        parser.error(f"--bins must start at 0 and increase, got {args.bins}")
    run_files = ("checkpoint/state.json", "metrics.json", "config.json")
    # The model comes from --run alone; --data gives only its data.
    for folder, names in ((args.run, (*run_files, "best_model.zip")), (args.data, run_files)):
        if folder is not None and not all((folder / name).is_file() for name in names):
            parser.error(f"{folder} holds no imitation run (it lacks one of {', '.join(names)})")
    run = json.loads((args.run / "config.json").read_text())
    env_kwargs = run["hyperparams"].get("env_kwargs") or {}
    best = max(json.loads((args.run / "metrics.json").read_text()), key=validation_score)
    source = args.run if args.data is None else args.data
    dataset = Dataset.load(
        source / "checkpoint" / "dataset.npz", json.loads((source / "checkpoint" / "state.json").read_text())["pairs"]
    )
    extras = dataset.extra_arrays()
    if "gaps" not in extras:
        parser.error(f"{source} stored no gaps: it trained with safety_weight 0")
    if args.data is None:
        # One pair per env step, in order: the pairs past the best round's step count came after its fit.
        start = int(best["timesteps"])
        if start >= len(dataset):
            parser.error(f"{args.run}'s best model is of its last round ({start:,} steps): no pair is unseen by it")
        described = f"the {len(dataset) - start:,} pairs its run gained after it"
    else:
        other = json.loads((args.data / "config.json").read_text())
        observed = [(run["env_id"], env_kwargs), (other["env_id"], other["hyperparams"].get("env_kwargs") or {})]
        if observed[0] != observed[1]:
            parser.error(f"--data {args.data} ran {observed[1]}, the model {observed[0]}: not the same env and observation")
        if other["seed"] == run["seed"]:
            parser.error(f"--data {args.data} has the model's seed {run['seed']}: it drove through the model's training scenes")
        # The first round's pairs are the expert's own demonstrations; the learners' states come after them.
        start = int(json.loads((args.data / "metrics.json").read_text())[0]["timesteps"])
        if start >= len(dataset):
            parser.error(f"--data {args.data} holds only its first round's pairs (the expert's): no learner drove there")
        described = f"the {len(dataset) - start:,} pairs the learners of {args.data} drove to"
    observations, labels = dataset.arrays()
    observations = {key: value[start:] for key, value in observations.items()}
    labels, gaps, rows = labels[start:], extras["gaps"][start:], extras["rows"][start:]

    import torch

    torch.set_num_threads(1)
    env = make_training_env(run["env_id"], dict(env_kwargs), None, False)
    max_joint_step = float(env.unwrapped.max_joint_step)  # type: ignore[attr-defined]
    _, model = load_agent(str(args.run / "best_model.zip"), env)
    env.close()
    predicted = np.concatenate(
        [
            model.predict({key: value[i : i + CHUNK] for key, value in observations.items()}, deterministic=True)[0]
            for i in range(0, len(labels), CHUNK)
        ]
    )
    error = np.clip(predicted, -1.0, 1.0) - labels
    nearest = gaps.argmin(axis=1)
    smallest = gaps[np.arange(len(gaps)), nearest]
    extra_closing = np.einsum("bj,bj->b", rows[np.arange(len(rows)), nearest], error) * max_joint_step
    print(f"{args.run}: the best model ({best['timesteps']:,} steps) on {described}")
    print("smallest gap [mm]  share %  action RMS  labels' RMS  extra closing of the nearest gap [mm]: mean  p90")
    table = []
    for index, (low, high) in enumerate(zip(args.bins, [*args.bins[1:], float("inf")], strict=True)):
        # The first bin also takes any gap below 0 (a link inside an obstacle), so that no pair is left out.
        inside = (smallest >= (low if index else -np.inf)) & (smallest < high)
        if not inside.any():
            continue
        row = {
            "gap_from": low,
            "gap_to": high,
            "share": float(inside.mean()),
            "action_rmse": float(np.sqrt(np.mean(error[inside] ** 2))),
            "label_rms": float(np.sqrt(np.mean(labels[inside] ** 2))),
            "extra_closing_mean": float(extra_closing[inside].mean()),
            "extra_closing_p90": float(np.percentile(extra_closing[inside], 90)),
        }
        table.append(row)
        upper = f"{1000 * high:g}" if np.isfinite(high) else "up"
        print(
            f"{1000 * low:>6g} to {upper:<6} {100 * row['share']:8.1f}  {row['action_rmse']:10.3f}  {row['label_rms']:11.3f}"
            f"  {1000 * row['extra_closing_mean']:+10.2f}  {1000 * row['extra_closing_p90']:+6.2f}"
        )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps({"run": str(args.run), "data": str(source), "best_timesteps": best["timesteps"], "bins": table}, indent=2)
        )


if __name__ == "__main__":
    main()
