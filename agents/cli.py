"""The ``newtonpf`` command line.

Subcommands:

* ``reproduce``: the paper's Test 1 and Test 2 (``agents.reproduction``);
* ``eval``: score controllers on an environment (``agents.evaluation``);
* ``expert-sweep``: the Newton expert's success against clearance over its gains (``agents.expert_sweep``);
* ``train``: train an agent, resumably (``agents.training``);
* ``package``: ship a trained agent with its model card (``agents.pretrained``).

* ``compare``: learned agents against the controllers, in resumable cells (``agents.comparison``).

Bad input (an unknown env id, a count out of range, a bad ``--env-kwargs``) ends
the command with one line on stderr, naming the value and the valid range, and
exit status 2, as argparse does for its own errors. Every ``ValueError`` is taken
for bad input; ``NEWTONPF_TRACEBACK=1`` shows its traceback instead.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

from gym_newtonpf import ENV_IDS
from gym_newtonpf.safety_filter import SAFETY_FILTER_MODES


def _reproduce(args: argparse.Namespace) -> int:
    from agents.reproduction.run import reproduce

    outcome = reproduce(args.out, make_figures=not args.no_figures, sensitivity=args.sensitivity, show_progress=not args.quiet)
    print(f"report: {outcome['report']}")
    print(f"results: {outcome['results']}")
    for criterion, holds, evidence in outcome["acceptance"]:
        print(f"  [{'ok' if holds else 'FAIL'}] {criterion}: {evidence}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: the message and where to find the usage, not the usage itself."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _eval(args: argparse.Namespace) -> int:
    import json

    from agents.evaluation import evaluate, format_table, parse_env_kwargs
    from agents.statistics import half_width

    kwargs = parse_env_kwargs(args.env_kwargs)
    summaries = []
    controllers = args.controller if args.controller is not None else ([] if args.agent else ["newton"])
    if args.damping is not None:
        # Checked before the first episode, so that a bad pairing does not fail after a long first run.
        from gym_newtonpf.expert import uniform_damping

        uniform_damping(args.damping, "--damping")
        if controllers != ["newton"]:
            given = ", ".join(controllers) if controllers else "none (only --agent)"
            raise ValueError(
                "--damping applies to Newton's method only: give --controller newton and no other controller "
                f"(agents beside it run undamped), got the controllers: {given}"
            )
    runs = [(controller, None) for controller in controllers] + [("agent", spec) for spec in args.agent]
    for controller, agent in runs:
        summaries.append(
            evaluate(
                args.env,
                controller,
                args.episodes,
                args.seed,
                kwargs,
                gif_dir=args.gif,
                progress=not args.quiet,
                lookahead=args.lookahead,
                gains=args.gains,
                agent=agent,
                safety_filter=args.safety_filter,
                damping=None if agent is not None else args.damping,
            )
        )
        if summaries[-1].get("interrupted"):
            break
    print(f"{args.env}: {summaries[0]['episodes']} episodes from seed {args.seed}")
    print(format_table(summaries))
    widest = max(half_width(s["success_ci95"], s["success_rate"]) for s in summaries)
    print(f"95% Wilson intervals; the widest success interval is ±{100 * widest:.1f} points")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        document = summaries[0] if len(summaries) == 1 else summaries
        args.json.write_text(json.dumps(document, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 130 if summaries[-1].get("interrupted") else 0


def _expert_sweep(args: argparse.Namespace) -> int:
    from agents.expert_sweep import run_sweep, sweep_cells, write_outputs
    from controllers._validation import check_positive_int

    check_positive_int("episodes", args.episodes)
    check_positive_int("seed", args.seed, minimum=0)
    check_positive_int("workers", args.workers)
    for lookahead in args.lookahead:
        check_positive_int("lookahead", lookahead, minimum=0)
    for env_id in args.envs:
        if env_id not in ENV_IDS:
            raise ValueError(f"--envs takes our ids ({', '.join(ENV_IDS)}), got {env_id!r}")
    cells = sweep_cells(args.envs, args.lookahead)
    results = run_sweep(args.out, cells, args.episodes, args.seed, args.workers, progress=not args.quiet)
    for name, path in write_outputs(args.out, results).items():
        print(f"{name}: {path}")
    return 0


def _train(args: argparse.Namespace) -> int:
    import json

    from agents.training import train_any

    if args.env not in ENV_IDS:
        raise ValueError(f"--env takes our ids ({', '.join(ENV_IDS)}), got {args.env!r}")
    result = train_any(
        args.algo,
        args.env,
        args.seed,
        args.out,
        steps=args.steps,
        config=args.config,
        n_envs=args.n_envs,
        safety_filter=args.safety_filter,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        torch_threads=args.torch_threads,
        init=args.init,
        progress=not args.quiet,
        reverse_starts=args.reverse_starts,
        filter_penalty=args.filter_penalty,
        keep_checkpoints=args.keep_checkpoints,
    )
    print(json.dumps(result, indent=2))
    return 0


def _reselect(args: argparse.Namespace) -> int:
    from agents.reselection import RESELECTED_MODEL, format_reselection, reselect

    document = reselect(args.run, episodes=args.episodes, top=args.top, progress=not args.quiet)
    print(format_reselection(document))
    print(f"chosen: the model of {document['chosen']:,} steps, copied to {args.run / RESELECTED_MODEL}")
    return 0


def _listed(values: list[str]) -> list[str]:
    """``values`` with comma-separated entries split, so that ``--controllers newton,gradient`` means two."""
    return [item for value in values for item in value.split(",") if item]


def _budgets(values: Sequence[str] | None) -> int | dict[str, int] | None:
    """``--steps N`` (every trained cell) or ``--steps ALGO=N ...`` (per algorithm) as ``Settings.steps``."""
    if not values:
        return None
    if len(values) == 1 and "=" not in values[0]:
        try:
            return int(values[0])
        except ValueError:
            raise ValueError(f"--steps takes N or ALGO=N entries, got {values[0]!r}") from None
    budgets = {}
    for value in values:
        algo, separator, steps = value.partition("=")
        if not separator:
            raise ValueError(f"--steps takes one N, or only ALGO=N entries, got {value!r}")
        if algo in budgets:
            raise ValueError(f"--steps names {algo!r} twice")
        try:
            budgets[algo] = int(steps)
        except ValueError:
            raise ValueError(f"--steps {value!r}: the budget must be an integer number of env steps") from None
    return budgets


def _compare(args: argparse.Namespace) -> int:
    from agents.comparison import Settings, build_cells, run_comparison, write_outputs
    from agents.comparison_report import build_rows, format_table

    if args.pretrained and args.steps is not None:
        raise ValueError("--steps is a training budget, and --pretrained trains nothing")
    if args.pretrained and args.seeds is not None:
        raise ValueError("--seeds are training seeds, and --pretrained trains nothing (a shipped agent has its card's)")
    if args.sweep is not None and not args.sweep.is_file():
        raise ValueError(f"--sweep {str(args.sweep)!r} is not a file (an expert-sweep's sweep.json)")
    settings = Settings(
        episodes=args.episodes,
        test_seed=args.test_seed,
        steps=_budgets(args.steps),
        eval_episodes=args.eval_episodes,
        eval_freq=args.eval_freq,
    )
    seeds = args.seeds if args.seeds is not None else [0]
    agents = None if args.agents is None else _listed(args.agents)
    cells = build_cells(_listed(args.envs), agents, _listed(args.controllers), seeds, args.safety_filter, args.pretrained)
    documents = run_comparison(args.out, cells, settings, args.backend, args.workers, args.ray_address, progress=not args.quiet)
    paths = write_outputs(args.out, documents, settings, args.sweep, gif=not args.no_gif)
    print(format_table(build_rows(documents)))
    for name, path in paths.items():
        print(f"{name}: {path}")
    failed = [d["key"] for d in documents if d["status"] != "done"]
    if failed:
        print(f"{len(failed)} cells failed (see comparison.md): {', '.join(failed)}")
    return 1 if failed else 0


def _package(args: argparse.Namespace) -> int:
    from agents.pretrained import package_agent

    folder = package_agent(args.run, args.name, args.eval, args.model, note=args.note)
    print(f"packaged {folder}: newtonpf eval --agent pretrained:{args.name}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``newtonpf``."""
    parser = _Parser(prog="newtonpf", description="Newton potential-field control: experiments and benchmarks.")
    commands = parser.add_subparsers(dest="command", required=True)
    reproduce = commands.add_parser(
        "reproduce",
        help="reproduce the paper's Test 1 and Test 2",
        description="Run Test 1 and Test 2 of Safeea et al. (2020); write report.md, results.json and PNG figures.",
    )
    reproduce.add_argument("--out", type=Path, default=Path("reproduction"), help="output folder (default: ./reproduction)")
    reproduce.add_argument("--no-figures", action="store_true", help="skip the figures")
    reproduce.add_argument(
        "--sensitivity", action="store_true", help="also run Test 2 over a grid of the parameters the paper leaves open (slow)"
    )
    reproduce.add_argument("--quiet", action="store_true", help="no progress bar")
    reproduce.set_defaults(handler=_reproduce)

    from agents.evaluation import CONTROLLERS
    from agents.seeds import TEST_SEED
    from gym_newtonpf.expert import DEFAULT_GAINS, DEFAULT_LOOKAHEAD, EXPERT_GAINS

    evaluation = commands.add_parser(
        "eval",
        help="score controllers on an environment",
        description="Run N episodes per controller (episode i seeded S+i); print a comparison table; "
        "optionally write JSON and GIFs.",
    )
    evaluation.add_argument("--env", required=True, help="a registered id, e.g. NewtonPF/PlanarReach-v1")
    evaluation.add_argument(
        "--controller",
        nargs="+",
        choices=CONTROLLERS,
        help="one or more controllers (default: newton, or none when --agent is given)",
    )
    evaluation.add_argument("--episodes", type=int, default=100, help="episodes per controller (default: 100)")
    evaluation.add_argument(
        "--seed",
        type=int,
        default=TEST_SEED,
        help=f"seed of the first episode (default: {TEST_SEED:,}, the first test scene; lower seeds served design)",
    )
    evaluation.add_argument(
        "--agent",
        nargs="+",
        default=[],
        metavar="PATH",
        help="trained SB3 agents to score beside the controllers: a model zip, or ALGO:PATH (ppo, sac, td3)",
    )
    evaluation.add_argument("--env-kwargs", nargs="*", default=[], metavar="K=V", help="extra gym.make keyword arguments")
    evaluation.add_argument(
        "--lookahead",
        type=int,
        default=DEFAULT_LOOKAHEAD,
        help=f"waypoints the controllers may try in their model per episode; 0 = plain reactive (default: {DEFAULT_LOOKAHEAD})",
    )
    evaluation.add_argument(
        "--gains",
        choices=EXPERT_GAINS,
        default=DEFAULT_GAINS,
        help=f"the controllers' potential gains: margin keeps a 2 cm p10 clearance, paper skims (default: {DEFAULT_GAINS})",
    )
    evaluation.add_argument(
        "--damping",
        type=float,
        metavar="L",
        help="Newton's damping [m^2] (both DampingParams fields; default: its own, 1): a larger one turns its step "
        "towards the gradient's; newton only",
    )
    evaluation.add_argument(
        "--safety-filter",
        nargs="?",
        const="scale",
        choices=SAFETY_FILTER_MODES,
        help="pass every action through the expert's velocity damper first: scale it down (scale, the default) or "
        "project it onto the damper's bounds, so that a pressed arm slides (project)",
    )
    evaluation.add_argument("--json", type=Path, help="write the summary (a list for several controllers)")
    evaluation.add_argument("--gif", type=Path, help="folder for a GIF of each controller's first episode")
    evaluation.add_argument("--quiet", action="store_true", help="no progress bar")
    evaluation.set_defaults(handler=_eval)

    from agents.expert_sweep import SWEEP_ENVS
    from agents.seeds import VALIDATION_SEED

    sweep = commands.add_parser(
        "expert-sweep",
        help="the Newton expert's success against clearance over its repulsion gains",
        description="Evaluate Newton over a grid of k_rep and rho1 on the validation scenes; write sweep.json, "
        "sweep.md and front.png. Finished cells are kept in OUT/cells; a rerun resumes.",
    )
    sweep.add_argument("--out", type=Path, default=Path("results/expert_sweep"), help="output folder")
    sweep.add_argument("--envs", nargs="+", default=list(SWEEP_ENVS), help="levels (default: easy, medium, hard)")
    sweep.add_argument("--lookahead", nargs="+", type=int, default=[16, 0], help="lookahead settings (default: 16 0)")
    sweep.add_argument("--episodes", type=int, default=100, help="episodes per cell (default: 100)")
    sweep.add_argument("--seed", type=int, default=VALIDATION_SEED, help=f"first validation seed (default: {VALIDATION_SEED:,})")
    sweep.add_argument("--workers", type=int, default=1, help="processes (default: 1)")
    sweep.add_argument("--quiet", action="store_true", help="no progress bar")
    sweep.set_defaults(handler=_expert_sweep)

    from agents.imitation import IMITATION_RUNS
    from agents.training import SB3_RUNS

    training = commands.add_parser(
        "train",
        help="train an agent (SB3 RL); rerunning the same command resumes",
        description="Train with hyperparameters from a zoo-format YAML (agents/configs/ALGO.yml by default), validating "
        "and checkpointing on the validation scenes; writes OUT/model.zip, OUT/best_model.zip, OUT/metrics.json, "
        "OUT/config.json and TensorBoard logs. Rerun the same command to resume after an interruption.",
    )
    training.add_argument("--algo", required=True, choices=[*SB3_RUNS, *IMITATION_RUNS, "waypoint"], help="what to train")
    training.add_argument("--env", default="NewtonPF/PlanarReach-v1", help="one of our ids (default: NewtonPF/PlanarReach-v1)")
    training.add_argument("--seed", type=int, default=0, help="run seed: network and training scenes (default: 0)")
    training.add_argument("--steps", type=int, help="total env steps (default: the config's n_timesteps)")
    training.add_argument("--out", type=Path, required=True, help="the run's folder")
    training.add_argument("--config", type=Path, help="a zoo-format YAML (default: agents/configs/ALGO.yml)")
    training.add_argument("--n-envs", type=int, help="parallel envs (default: the config's n_envs)")
    training.add_argument(
        "--safety-filter",
        nargs="?",
        const="scale",
        choices=SAFETY_FILTER_MODES,
        help="train and validate behind the expert's damper: scale (the default) or project (see newtonpf eval)",
    )
    training.add_argument("--eval-freq", type=int, help="env steps between validations (default: a twentieth of the run)")
    training.add_argument("--eval-episodes", type=int, default=50, help="validation episodes each time (default: 50)")
    training.add_argument("--init", type=Path, help="ppo_from_dagger: the DAgger run's model.zip to start from")
    training.add_argument(
        "--reverse-starts",
        type=float,
        default=0.0,
        metavar="P",
        help="RL: a share P of the training resets try a start on the way to a configuration at the goal (default: 0)",
    )
    training.add_argument(
        "--filter-penalty",
        type=float,
        default=0.0,
        metavar="K",
        help="RL, with --safety-filter: take K (1 - s) from each training step's reward, s the filter's scale; "
        "K < 0.8/300 on the dense reward, 1/300 on the sparse one (default: 0)",
    )
    training.add_argument(
        "--keep-checkpoints",
        action="store_true",
        help="RL: keep every validated model in OUT/validated/, for newtonpf reselect (about 2 MB each)",
    )
    training.add_argument(
        "--torch-threads", type=int, default=1, help="threads torch may use (default: 1; more oversubscribe a shared machine)"
    )
    training.add_argument("--quiet", action="store_true", help="no progress bar")
    training.set_defaults(handler=_train)

    reselection = commands.add_parser(
        "reselect",
        help="choose a run's checkpoint again, on more validation scenes",
        description="Score the best checkpoints of a newtonpf train --keep-checkpoints run on new validation scenes "
        "(after the ones it was trained with) and copy the best to OUT/reselected_model.zip.",
    )
    reselection.add_argument("--run", type=Path, required=True, help="the run's folder (newtonpf train --out)")
    reselection.add_argument("--episodes", type=int, default=300, help="new validation scenes per candidate (default: 300)")
    reselection.add_argument("--top", type=int, default=5, help="candidates, the run's best on its validation (default: 5)")
    reselection.add_argument("--quiet", action="store_true", help="no progress bar")
    reselection.set_defaults(handler=_reselect)

    from agents.comparison import BACKENDS, CONTROLLER_METHODS, DEFAULT_EPISODES, FILTER_MODES

    comparison = commands.add_parser(
        "compare",
        help="learned agents against the Newton controllers, with confidence intervals and plots",
        description="Train (or, with --pretrained, load the shipped) agents and evaluate them beside the controllers on "
        "the same test scenes, one resumable cell per env x method x training seed; write comparison.md, "
        "comparison.json and plots in OUT. Rerunning the same command skips the finished cells.",
    )
    comparison.add_argument(
        "--envs", nargs="+", default=list(SWEEP_ENVS), help="our ids (default: the random levels easy, medium, hard)"
    )
    comparison.add_argument(
        "--agents",
        nargs="+",
        help="algorithms of newtonpf train, by spaces or commas (default: with --pretrained, every shipped agent; else none)",
    )
    comparison.add_argument(
        "--controllers",
        nargs="*",
        default=list(CONTROLLER_METHODS),
        help=f"controllers, from {', '.join(CONTROLLER_METHODS)}, by spaces or commas (default: all)",
    )
    comparison.add_argument(
        "--seeds",
        nargs="+",
        type=int,
        help="training seeds of trained cells (default: 0); a shipped agent has its own",
    )
    comparison.add_argument(
        "--episodes", type=int, default=DEFAULT_EPISODES, help=f"test episodes per cell (default: {DEFAULT_EPISODES})"
    )
    comparison.add_argument("--test-seed", type=int, default=TEST_SEED, help=f"first test seed (default: {TEST_SEED:,})")
    comparison.add_argument(
        "--steps",
        nargs="+",
        metavar="N|ALGO=N",
        help="training budget per trained cell [env steps]: one N, or ALGO=N per algorithm (default: each config's)",
    )
    comparison.add_argument("--eval-episodes", type=int, default=50, help="validation episodes while training (default: 50)")
    comparison.add_argument(
        "--eval-freq", type=int, help="env steps between validations while training, RL (default: a twentieth of the run)"
    )
    comparison.add_argument("--out", type=Path, default=Path("results/compare"), help="output folder (default: results/compare)")
    comparison.add_argument("--pretrained", action="store_true", help="evaluate the shipped agents instead of training")
    comparison.add_argument(
        "--safety-filter",
        choices=list(FILTER_MODES),
        default="off",
        help="learned cells behind the damper: off, on or both (under off, an agent shipped from behind it is scored behind it)",
    )
    comparison.add_argument("--backend", choices=BACKENDS, default="local", help="local process pool or a Ray cluster")
    comparison.add_argument("--ray-address", help="an existing Ray cluster (ray start --head); default: a local Ray instance")
    comparison.add_argument("--workers", type=int, default=2, help="processes (local) or CPUs of a local Ray (default: 2)")
    comparison.add_argument("--sweep", type=Path, help="an expert-sweep's sweep.json, drawn as the Newton front")
    comparison.add_argument("--no-gif", action="store_true", help="skip the side-by-side GIF")
    comparison.add_argument("--quiet", action="store_true", help="no progress bars")
    comparison.set_defaults(handler=_compare)

    package = commands.add_parser(
        "package",
        help="ship a trained agent under agents/pretrained/NAME with its model card",
        description="Copy a run's model and agent card into agents/pretrained/NAME and write card.json and MODEL_CARD.md "
        "from its config and a test-seed evaluation (newtonpf eval --agent ... --json EVAL).",
    )
    package.add_argument("--run", type=Path, required=True, help="the run's folder (newtonpf train --out)")
    package.add_argument("--name", required=True, help="the name for pretrained:NAME")
    package.add_argument("--eval", type=Path, required=True, help="the agent's newtonpf eval JSON on the test seeds")
    package.add_argument("--model", default="best_model.zip", help="which zip of the run (default: best_model.zip)")
    package.add_argument("--note", default="", help="a sentence for the model card (how it was measured, what it is for)")
    package.set_defaults(handler=_package)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``newtonpf`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args))
    except ValueError as error:
        # Our bad-input errors are ValueErrors that name the value and the range: one line, not a traceback.
        # NEWTONPF_TRACEBACK=1 shows the traceback instead, for a ValueError that is a bug rather than bad input.
        if os.environ.get("NEWTONPF_TRACEBACK"):
            raise
        parser.exit(2, f"newtonpf {args.command}: error: {error} (NEWTONPF_TRACEBACK=1 shows where)\n")


if __name__ == "__main__":
    sys.exit(main())
