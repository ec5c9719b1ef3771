"""What does the tip script alone reach? The baseline that ``--algo ppo_ee_goal`` corrects (README, RL).

    .venv/bin/python studies/tip_script.py --episodes 1100 --json results/tip_script.json

``EndEffectorShapeTowardGoal`` (``gym_newtonpf/end_effector_action.py``) adds the agent's action to a step that
heads the tip straight for the goal. This study drives it with the zero action, the script on its own, on the
test scenes of ``--env`` (seed 2,000,000 + i, as ``newtonpf eval``), behind the safety filter that scales an action
down, behind the one that projects it (``SafetyFilter(mode="project")``) and without either (``--filters`` picks
some of them), and prints success and collisions with their 95 % Wilson intervals. The script knows the goal and the arm's
kinematics, nothing of the obstacles; what an agent trained through the wrapper reaches beyond these figures is
what it learned. 1,100 episodes per setting on easy took about 6 min each on the 2-core CI machine, beside a
training run.

    .venv/bin/python studies/tip_script.py --episodes 1100 --filters project --json results/tip_script_project.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import gym_newtonpf  # noqa: F401  (registers the envs)
from agents.evaluation import ZeroPolicy, format_rate, make_env, run_episode, summarise, wrap_env
from agents.seeds import TEST_SEED

WRAPPER = "gym_newtonpf.end_effector_action.EndEffectorShapeTowardGoal"
#: Each setting: its name in the JSON, the safety filter (:func:`agents.evaluation.safety_filter_setting`).
SETTINGS: dict[str, tuple[str, bool | str]] = {
    "scale": ("filter", True),
    "project": ("project_filter", "project"),
    "off": ("no_filter", False),
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="NewtonPF/PlanarReachEasy-v1", help="one of our random levels")
    parser.add_argument("--episodes", type=int, default=200, help="test scenes per setting (default 200)")
    parser.add_argument("--json", type=Path, help="write the summaries here")
    parser.add_argument(
        "--filters", nargs="+", choices=SETTINGS, default=list(SETTINGS), help="the settings to run (default: all three)"
    )
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    result: dict[str, Any] = {"env_id": args.env, "wrapper": WRAPPER, "seed": TEST_SEED}
    for setting in args.filters:
        name, safety_filter = SETTINGS[setting]
        env = wrap_env(make_env(args.env), WRAPPER, safety_filter)
        policy = ZeroPolicy(env)  # the wrapper's zero action: the script alone
        records = [run_episode(env, policy, TEST_SEED + i) for i in range(args.episodes)]
        env.close()
        summary = summarise(args.env, "tip script", TEST_SEED, records)
        summary.pop("per_episode")
        result[name] = summary
        success = format_rate(summary["success_rate"], summary["success_ci95"])
        collisions = format_rate(summary["collision_rate"], summary["collision_ci95"])
        print(f"safety filter {setting}: success {success}, collisions {collisions} of {args.episodes}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
