"""``newtonpf train``: train an agent with stable-baselines3, resumably, validated as it goes.

A run lives in one folder ``OUT``::

    OUT/config.json        the resolved run: algorithm, env, seed, hyperparameters, library versions
    OUT/checkpoint/        the latest checkpoint: model.zip, replay_buffer.pkl (off-policy), state.json
    OUT/metrics.json       one validation record per evaluation (env steps, success, collisions, clearance, ...)
    OUT/best_model.zip     the checkpoint with the best validation success (fewest collisions on a tie)
    OUT/model.zip          the final model, written when the run finishes
    OUT/validated/         with ``keep_checkpoints``: every validated model, ``model_<env steps>.zip``,
                           for :func:`agents.reselection.reselect` to choose among on more scenes
    OUT/tensorboard/       SB3's logs, the validation figures among them (``tensorboard --logdir OUT``)

**Validation.** Every ``eval_freq`` env steps the policy (deterministic) runs
``eval_episodes`` episodes on the validation scenes, seeds
:data:`~agents.seeds.VALIDATION_SEED` + i, through the same
:func:`~agents.evaluation.run_episode` as ``newtonpf eval``; a checkpoint is
written right after. Test scenes are never touched.

**Resuming.** ``state.json`` is written last, so a checkpoint exists only once it
is whole. Rerunning the same command on the same ``OUT`` loads the checkpoint
(model, optimiser, replay buffer, metrics and the step count) and trains on to
the same total, so an interruption costs at most the steps since the last
checkpoint. A resumed run is not bit-identical to an uninterrupted one: its
environments restart their episodes. A command whose algorithm, env, seed,
steps, environments, safety filter, hyperparameters, reverse starts or filter
penalty differ from ``config.json`` is refused rather than mixed in.

**Threads.** torch runs on ``torch_threads`` threads (1 by default). Its own
default, a thread per core, oversubscribes a 2-core machine as soon as a second
process runs: a BC gradient step measured 15 ms on one thread and 210 ms on two
with another training run beside it.

**Training scenes.** Environment ``i`` of a run with seed ``s`` is seeded
``TRAINING_SEEDS[0] + 1000 s + 16 r + i`` on the ``r``-th (re)start, inside the
training range of :mod:`agents.seeds`; its later scenes come from that seeded
generator.
"""

from __future__ import annotations

import inspect
import json
import os
import platform
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from numbers import Real
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.evaluation import make_env, run_episode, safety_filter_setting, summarise, wrap_env
from agents.loading import AGENT_CARD, algorithm_class, write_agent_card
from agents.seeds import TRAINING_SEEDS, VALIDATION_SEED, check_validation_episodes
from agents.zoo_config import WrapperSpec, ZooHyperparams, check_wrappers, config_path, read_entry, resolve
from controllers._validation import check_non_negative, check_positive_int
from gym_newtonpf.discounted_shaping import DiscountedShaping
from gym_newtonpf.residual import ResidualAction
from gym_newtonpf.reverse_starts import ReverseStarts
from gym_newtonpf.safety_filter import SECURITY_DISTANCE

#: ``--algo`` names trained by an SB3 algorithm, with that algorithm and the shipped config file.
SB3_RUNS = {
    "ppo": ("ppo", "ppo"),
    "sac": ("sac", "sac"),
    "td3": ("td3", "td3"),
    "sac_her": ("sac", "sac_her"),
    "td3_her": ("td3", "td3_her"),
    "residual_ppo": ("ppo", "residual_ppo"),
    "residual_sac": ("sac", "residual_sac"),
    "ppo_ee": ("ppo", "ppo_ee"),
    "ppo_ee_shape": ("ppo", "ppo_ee_shape"),
    "ppo_ee_goal": ("ppo", "ppo_ee_goal"),
    "ppo_from_dagger": ("ppo", "ppo_from_dagger"),
}
#: Runs that start from another run's policy (``init``), e.g. PPO fine-tuning the DAgger learner.
INIT_RUNS = ("ppo_from_dagger",)
#: What a rerun must share with the run in its folder to resume it.
COMPARED_KEYS = (
    "algo",
    "env_id",
    "seed",
    "steps",
    "n_envs",
    "safety_filter",
    "security_distance",
    "eval_freq",
    "eval_episodes",
    "hyperparams",
    "init",
    "reverse_starts",
    "filter_penalty",
)
#: The subfolder of a run's folder that holds every validated model (``keep_checkpoints``).
VALIDATED_DIR = "validated"
#: Largest run seed whose training scenes stay inside ``TRAINING_SEEDS``.
MAX_SEED = (TRAINING_SEEDS[1] - TRAINING_SEEDS[0]) // 1000 - 1
#: Restarts a run may have before its env seeds would reach the next run seed's.
MAX_RESTARTS = 1000 // 16 - 1


def library_versions() -> dict[str, str]:
    """Versions of Python and of every library a run depends on."""
    from importlib.metadata import version

    names = ("gym-newtonpf", "numpy", "numba", "scipy", "gymnasium", "pybullet", "stable-baselines3", "torch")
    return {"python": platform.python_version(), **{name: version(name) for name in names}}


@dataclass(frozen=True)
class RunSpec:
    """What ``newtonpf train`` was asked for.

    Attributes:
        algo: A key of :data:`SB3_RUNS`.
        env_id: One of our registered ids.
        seed: Run seed, 0 to :data:`MAX_SEED`; fixes the network initialisation and the training scenes.
        out: The run's folder.
        steps: Total env steps, all envs together; the config's ``n_timesteps`` if ``None``.
        config: A zoo-format YAML file; the shipped ``agents/configs/<algo>.yml`` if ``None``.
        n_envs: Parallel envs; the config's ``n_envs`` if ``None``.
        safety_filter: Wrap every env (training and validation) in :class:`~gym_newtonpf.safety_filter.SafetyFilter`:
            ``True`` or ``"scale"`` for the scale, ``"project"`` for the projecting filter; stored as
            :func:`~agents.evaluation.safety_filter_setting` gives it.
        eval_freq: Env steps between validations and checkpoints; a twentieth of the run if ``None``.
        eval_episodes: Validation episodes per evaluation.
        torch_threads: Threads torch may use (module docstring).
        init: A PPO zip whose policy weights the run starts from (:data:`INIT_RUNS`); the
            config's ``policy_kwargs`` must build the same network.
        reverse_starts: Share of training resets, in [0, 1], that try a start on the way to the goal
            (:class:`~gym_newtonpf.reverse_starts.ReverseStarts`); validation always starts upright.
        filter_penalty: :math:`\\kappa \\ge 0` of the safety filter's intervention penalty on the training envs
            (:class:`~gym_newtonpf.safety_filter.SafetyFilter`); needs ``safety_filter``. Validation is unpenalised.
        keep_checkpoints: Keep every validated model in ``OUT/validated/`` (a PPO model of the shipped size is
            2.2 MB, so 20 validations take some 45 MB). It changes no step of training and is not compared on a
            rerun, so a resumed run keeps its models only from the validations of a command that asks for it.
    """

    algo: str
    env_id: str
    seed: int
    out: Path
    steps: int | None = None
    config: Path | None = None
    n_envs: int | None = None
    safety_filter: bool | str = False
    eval_freq: int | None = None
    eval_episodes: int = 50
    torch_threads: int = 1
    init: Path | None = None
    reverse_starts: float = 0.0
    filter_penalty: float = 0.0
    keep_checkpoints: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "safety_filter", safety_filter_setting(self.safety_filter))
        check_positive_int("torch_threads", self.torch_threads)
        check_non_negative("filter_penalty", self.filter_penalty)
        if self.filter_penalty and not self.safety_filter:
            raise ValueError(f"filter_penalty {self.filter_penalty} needs safety_filter, whose interventions it penalises")
        reverse = self.reverse_starts
        if isinstance(reverse, bool) or not isinstance(reverse, Real) or not 0.0 <= reverse <= 1.0:
            raise ValueError(f"reverse_starts must be a share in [0, 1], got {reverse!r}")
        if self.algo not in SB3_RUNS:
            raise ValueError(f"algo must be one of {', '.join(SB3_RUNS)}, got {self.algo!r}")
        if (self.algo in INIT_RUNS) != (self.init is not None):
            raise ValueError(f"init (a policy to start from) goes with {', '.join(INIT_RUNS)} and only then, got {self.init!r}")
        if self.init is not None and not Path(self.init).is_file():
            raise ValueError(f"init {str(self.init)!r} is not a file")
        check_positive_int("seed", self.seed, minimum=0)
        if self.seed > MAX_SEED:
            raise ValueError(f"seed must be in [0, {MAX_SEED}] (its scenes must stay in the training seeds), got {self.seed}")
        for name in ("steps", "n_envs", "eval_freq"):
            if getattr(self, name) is not None:
                check_positive_int(name, getattr(self, name))
        check_validation_episodes(self.eval_episodes)


def resolve_run(spec: RunSpec) -> tuple[ZooHyperparams, dict[str, Any]]:
    """The run's hyperparameters and the document ``config.json`` holds."""
    path = spec.config if spec.config is not None else config_path(SB3_RUNS[spec.algo][1])
    entry = read_entry(path, spec.env_id)
    hyper = resolve(entry)
    check_shaping_discount(hyper, SB3_RUNS[spec.algo][0])
    steps = spec.steps if spec.steps is not None else hyper.n_timesteps
    n_envs = spec.n_envs if spec.n_envs is not None else hyper.n_envs
    eval_freq = spec.eval_freq if spec.eval_freq is not None else max(1, steps // 20)
    document = {
        "algo": spec.algo,
        "algorithm": SB3_RUNS[spec.algo][0],
        "env_id": spec.env_id,
        "seed": spec.seed,
        "steps": steps,
        "n_envs": n_envs,
        "safety_filter": spec.safety_filter,
        # What the filter is: a run resumed across a change of it would mix two filters.
        "security_distance": SECURITY_DISTANCE if spec.safety_filter else None,
        "eval_freq": eval_freq,
        "eval_episodes": spec.eval_episodes,
        "validation_seed": VALIDATION_SEED,
        "config_file": str(path),
        "hyperparams": entry,
        "init": None if spec.init is None else str(spec.init),
        # None rather than 0, so that the runs from before the option resume.
        "reverse_starts": spec.reverse_starts or None,
        "filter_penalty": spec.filter_penalty or None,
    }
    return hyper, document


def wrappers_of_class(spec: WrapperSpec, cls: type) -> list[dict[str, Any]]:
    """The keyword arguments of each wrapper in ``spec`` that is ``cls`` or a subclass of it.

    Raises:
        ValueError: If ``spec`` names a wrapper that :func:`~agents.zoo_config.check_wrappers` refuses.
    """
    return [kwargs for wrapper, kwargs in check_wrappers(spec) if isinstance(wrapper, type) and issubclass(wrapper, cls)]


def check_shaping_discount(hyper: ZooHyperparams, algorithm: str) -> None:
    """Refuse a :class:`~gym_newtonpf.discounted_shaping.DiscountedShaping` whose ``gamma`` is not the learner's.

    Its shaping is potential-based at its own ``gamma`` only, so a learner with another discount (the config's
    ``gamma``, or the algorithm's default where it gives none) would train on a reward that is not what the
    wrapper promises.

    Raises:
        ValueError: Naming both discounts.
    """
    for kwargs in wrappers_of_class(hyper.env_wrapper, DiscountedShaping):
        learner = hyper.model_kwargs.get("gamma")
        if learner is None:
            learner = inspect.signature(algorithm_class(algorithm)).parameters["gamma"].default
        if kwargs["gamma"] != learner:
            raise ValueError(
                f"DiscountedShaping's gamma {kwargs['gamma']!r} differs from the learner's gamma {learner!r}: the shaping "
                "is potential-based only at the learner's discount; give both the same"
            )


def _write_json(path: Path, document: Any) -> None:
    partial = path.with_suffix(path.suffix + ".partial")
    partial.write_text(json.dumps(document, indent=2, default=str) + "\n")
    os.replace(partial, path)


def open_run_folder(out: Path, document: dict[str, Any], compared: Sequence[str], extendable: bool = True) -> None:
    """Create ``out`` and write its ``config.json`` (``document``, the library versions, the command), or, when a run
    is there already, check that its config agrees with ``document`` on every key of ``compared``.

    A larger ``steps`` than the saved one extends the run (if ``extendable``): it goes on from its last
    checkpoint to the new budget, and ``config.json`` records the new budget and, under
    ``extended``, each extension's old budget and command.

    Raises:
        ValueError: If ``out`` holds a run that differs on one of them (a smaller budget included): resuming would
            mix two runs.
    """
    out.mkdir(parents=True, exist_ok=True)
    path = out / "config.json"
    if not path.is_file():
        _write_json(path, {**document, "versions": library_versions(), "command": sys.argv})
        return
    saved = json.loads(path.read_text())
    extends = extendable and "steps" in compared and isinstance(saved.get("steps"), int) and document["steps"] > saved["steps"]
    # Compared as JSON, so that a tuple and the list it was saved as, or a Path and its string, agree.
    different = [
        key
        for key in compared
        if json.loads(json.dumps(document[key], default=str)) != saved.get(key) and not (key == "steps" and extends)
    ]
    if different:
        raise ValueError(
            f"{out} holds a run with other {', '.join(different)}; resume it with the same command (or a larger --steps, "
            "with the same --eval-freq) or use another --out"
        )
    if extends:
        extensions = [*saved.get("extended", []), {"from_steps": saved["steps"], "command": sys.argv}]
        _write_json(path, {**saved, "steps": document["steps"], "extended": extensions})


def validated_path(out: Path, timesteps: int) -> Path:
    """Where a run kept with ``keep_checkpoints`` holds its model validated at ``timesteps`` env steps."""
    return out / VALIDATED_DIR / f"model_{timesteps}.zip"


def save_model(model: Any, path: Path) -> None:
    """``model.save(path)`` by way of a partial file, so that a kill mid-save leaves the old zip whole."""
    partial = path.with_name(path.stem + ".partial.zip")
    model.save(partial)
    os.replace(partial, path)


def make_training_env(
    env_id: str,
    env_kwargs: dict[str, Any],
    wrapper: WrapperSpec,
    safety_filter: bool | str,
    reverse_starts: float = 0.0,
    filter_penalty: float = 0.0,
) -> gym.Env[Any, Any]:
    """One env as the run trains and validates on it: our env, the safety filter if asked, then the config's wrapper.

    ``reverse_starts`` > 0 (training envs only) puts :class:`~gym_newtonpf.reverse_starts.ReverseStarts` around
    the env itself, so that every other wrapper sees its starts as the env's. ``filter_penalty`` (training envs
    only) is the filter's intervention penalty.
    """
    env = make_env(env_id, **env_kwargs)
    if reverse_starts:
        env = ReverseStarts(env, reverse_starts)
    return wrap_env(env, wrapper, safety_filter, filter_penalty)


def validation_record(
    env: gym.Env[Any, Any],
    policy: Any,
    episodes: int,
    first_seed: int = VALIDATION_SEED,
    on_episode: Callable[[], Any] | None = None,
) -> dict[str, Any]:
    """``policy`` (SB3's ``predict``, deterministic) on validation scenes ``first_seed + i``, ``i < episodes``.

    ``on_episode``, if given, is called after each episode (a progress bar's ``update``).

    Returns:
        ``episodes``, ``success_rate`` with its ``success_ci95``, ``collision_rate``, the
        10th percentile and median of the episode-minimum clearance [m], ``mean_return``
        and ``mean_steps``.
    """
    records = []
    for i in range(episodes):
        records.append(run_episode(env, policy, first_seed + i))
        if on_episode is not None:
            on_episode()
    summary = summarise("", "", first_seed, records)
    return {
        "episodes": len(records),
        "success_rate": summary["success_rate"],
        "success_ci95": summary["success_ci95"],
        "collision_rate": summary["collision_rate"],
        "min_clearance_p10": summary["min_clearance"]["p10"],
        "min_clearance_median": float(np.median([r.min_clearance for r in records])),
        "mean_return": summary["mean_return"],
        "mean_steps": summary["mean_steps"],
    }


def validation_score(record: dict[str, Any]) -> tuple[float, float]:
    """How a validation record ranks, higher first: its success rate, then the fewer collisions."""
    return (record["success_rate"], -record["collision_rate"])


def _validation_callback(run: Run) -> Any:
    """The SB3 callback that has ``run`` validate, log and checkpoint every ``eval_freq`` env steps."""
    from stable_baselines3.common.callbacks import BaseCallback

    class ValidateAndCheckpoint(BaseCallback):  # defined here: SB3 (torch) is imported only when training
        def __init__(self) -> None:
            super().__init__()
            self.next_eval = (run.start_steps // run.eval_freq + 1) * run.eval_freq

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next_eval:
                run.validate_and_checkpoint(self.model, self.logger)
                self.next_eval = (self.num_timesteps // run.eval_freq + 1) * run.eval_freq
            return True

    return ValidateAndCheckpoint()


def zero_final_action_layer(model: Any) -> None:
    """Zero the last layer of ``model``'s actor (PPO, SAC or TD3), so that its deterministic action starts at 0.

    A residual policy then starts exactly at the expert it corrects, as Silver et al. (2018) start theirs:
    SB3 initialises PPO's action layer near zero (orthogonal, gain 0.01) but SAC's and TD3's at full scale,
    which put a random correction of a few tenths on every expert action before any learning.
    """
    import torch

    policy = model.policy
    if hasattr(policy, "action_net"):  # PPO: the mean action is action_net's output
        layer = policy.action_net
    else:  # SAC: actor.mu is the mean's layer; TD3: actor.mu is a Sequential ending in Linear, Tanh
        layers = [module for module in model.actor.mu.modules() if isinstance(module, torch.nn.Linear)]
        layer = layers[-1]
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.zero_()
    if getattr(model, "actor_target", None) is not None:  # TD3 acts through a target copy in its updates
        model.actor_target.load_state_dict(model.actor.state_dict())


class Run:
    """One training run in its folder: build or resume, train, validate, checkpoint, finish.

    Use :func:`train`; this class holds the state its callback shares.
    """

    def __init__(self, spec: RunSpec) -> None:
        self.spec = spec
        self.out = spec.out
        self.hyper, self.document = resolve_run(spec)
        self.steps: int = self.document["steps"]
        self.eval_freq: int = self.document["eval_freq"]
        self.checkpoint = self.out / "checkpoint"
        self.metrics: list[dict[str, Any]] = []
        self.best: tuple[float, float] | None = None
        self.start_steps = 0
        self.restarts = 0
        self.wall_s = 0.0
        self._clock = time.perf_counter()
        self._eval_env: gym.Env[Any, Any] | None = None

    # --- the folder -------------------------------------------------------------------------
    def _load_state(self) -> dict[str, Any] | None:
        state_path = self.checkpoint / "state.json"
        if not state_path.is_file():
            return None
        state: dict[str, Any] = json.loads(state_path.read_text())
        return state

    def elapsed(self) -> float:
        return self.wall_s + time.perf_counter() - self._clock

    # --- validation -------------------------------------------------------------------------
    def validate(self, model: Any) -> dict[str, Any]:
        """Success, collisions and clearance of ``model`` on the validation scenes."""
        if self._eval_env is None:
            hyper = self.hyper
            self._eval_env = make_training_env(self.spec.env_id, hyper.env_kwargs, hyper.env_wrapper, self.spec.safety_filter)
        record = validation_record(self._eval_env, model, self.spec.eval_episodes)
        return {"timesteps": int(model.num_timesteps), "wall_s": round(self.elapsed(), 1), **record}

    def validate_and_checkpoint(self, model: Any, logger: Any) -> None:
        record = self.validate(model)
        self.metrics.append(record)
        for key in ("success_rate", "collision_rate", "min_clearance_p10", "mean_return", "mean_steps"):
            if record[key] is not None:
                logger.record(f"validation/{key}", record[key])
        logger.dump(record["timesteps"])
        score = validation_score(record)
        if self.best is None or score > self.best:
            self.best = score
            save_model(model, self.out / "best_model.zip")
        if self.spec.keep_checkpoints:
            kept = validated_path(self.out, record["timesteps"])
            if not kept.parent.is_dir():
                kept.parent.mkdir()
                # So that newtonpf eval scores a kept model in its env, as it does the run's own zips.
                shutil.copyfile(self.out / AGENT_CARD, kept.parent / AGENT_CARD)
            save_model(model, kept)
        self.save_checkpoint(model)

    def save_checkpoint(self, model: Any) -> None:
        self.checkpoint.mkdir(parents=True, exist_ok=True)
        save_model(model, self.checkpoint / "model.zip")
        if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
            partial = self.checkpoint / "replay_buffer.partial.pkl"
            model.save_replay_buffer(partial)
            os.replace(partial, self.checkpoint / "replay_buffer.pkl")
        _write_json(self.out / "metrics.json", self.metrics)
        # Last, so that a state.json always describes a whole checkpoint.
        state = {
            "timesteps": int(model.num_timesteps),
            "metrics": len(self.metrics),
            "best": self.best,
            "restarts": self.restarts,
            "wall_s": self.elapsed(),
        }
        _write_json(self.checkpoint / "state.json", state)

    # --- training ---------------------------------------------------------------------------
    def _make_vec_env(self) -> Any:
        from stable_baselines3.common.env_util import make_vec_env

        n_envs = self.document["n_envs"]
        seed = TRAINING_SEEDS[0] + 1000 * self.spec.seed + 16 * self.restarts
        if self.restarts > MAX_RESTARTS:
            raise ValueError(f"{self.out} was restarted {self.restarts} times; start a new run")
        hyper = self.hyper

        def make() -> gym.Env[Any, Any]:
            spec = self.spec
            return make_training_env(
                spec.env_id, hyper.env_kwargs, hyper.env_wrapper, spec.safety_filter, spec.reverse_starts, spec.filter_penalty
            )

        return make_vec_env(make, n_envs=n_envs, seed=seed)

    def _new_model(self, env: Any) -> Any:
        kwargs = dict(self.hyper.model_kwargs)
        noise_type, noise_std = kwargs.pop("noise_type", None), kwargs.pop("noise_std", None)
        if noise_type is not None:
            from stable_baselines3.common.noise import NormalActionNoise

            if noise_type != "normal":
                raise ValueError(f"noise_type must be 'normal', got {noise_type!r}")
            n_actions = env.action_space.shape[0]
            kwargs["action_noise"] = NormalActionNoise(np.zeros(n_actions), float(noise_std) * np.ones(n_actions))
        policy = kwargs.pop("policy")
        algorithm = algorithm_class(self.document["algorithm"])
        model = algorithm(
            policy, env, seed=self.spec.seed, device="cpu", tensorboard_log=str(self.out / "tensorboard"), verbose=0, **kwargs
        )
        if self.spec.init is None and wrappers_of_class(self.hyper.env_wrapper, ResidualAction):
            zero_final_action_layer(model)
        if self.spec.init is not None:
            start = algorithm.load(self.spec.init, device="cpu")
            try:
                model.policy.load_state_dict(start.policy.state_dict())
            except RuntimeError as error:
                raise ValueError(
                    f"init {str(self.spec.init)!r} has another network than the config's policy_kwargs build ({error})"
                ) from error
        return model

    def _resume(self, env: Any) -> Any:
        algorithm = algorithm_class(self.document["algorithm"])
        model = algorithm.load(
            self.checkpoint / "model.zip", env=env, device="cpu", tensorboard_log=str(self.out / "tensorboard")
        )
        buffer = self.checkpoint / "replay_buffer.pkl"
        if buffer.is_file():
            model.load_replay_buffer(buffer)
        return model

    def _check_filter_penalty(self) -> None:
        # The penalty's bound depends on the env's horizon and reward, known only once an env is made; made here,
        # before the folder is written, so that a refused penalty leaves nothing behind that a rerun would compare.
        spec, hyper = self.spec, self.hyper
        try:
            probe = make_training_env(
                spec.env_id, hyper.env_kwargs, hyper.env_wrapper, spec.safety_filter, filter_penalty=spec.filter_penalty
            )
        except ValueError as error:
            raise ValueError(f"--filter-penalty {spec.filter_penalty}: {error}") from error
        probe.close()

    def train(self, progress: bool = True) -> dict[str, Any]:
        import torch

        torch.set_num_threads(self.spec.torch_threads)
        if self.spec.filter_penalty:
            self._check_filter_penalty()
        open_run_folder(self.out, self.document, COMPARED_KEYS)
        state = self._load_state()
        if state is not None:
            all_metrics = json.loads((self.out / "metrics.json").read_text())
            self.metrics = all_metrics[: state["metrics"]]
            self.best = tuple(state["best"]) if state["best"] is not None else None  # type: ignore[assignment]
            self.start_steps, self.wall_s = int(state["timesteps"]), float(state["wall_s"])
            self.restarts = int(state["restarts"]) + 1
        if (self.out / "model.zip").is_file() and state is not None and self.start_steps >= self.steps:
            return self._result()
        write_agent_card(self.out, self.document["algorithm"], self.spec.env_id, self.hyper.env_wrapper, self.hyper.env_kwargs)
        env = self._make_vec_env()
        try:
            model = self._new_model(env) if state is None else self._resume(env)
            remaining = self.steps - int(model.num_timesteps)
            if remaining > 0:
                model.learn(
                    remaining,
                    callback=_validation_callback(self),
                    reset_num_timesteps=state is None,
                    progress_bar=progress,
                    tb_log_name="run",
                )
            if not self.metrics or self.metrics[-1]["timesteps"] < model.num_timesteps:
                self.validate_and_checkpoint(model, model.logger)
            save_model(model, self.out / "model.zip")
        finally:
            env.close()
            if self._eval_env is not None:
                self._eval_env.close()
        return self._result()

    def _result(self) -> dict[str, Any]:
        result = {
            "out": str(self.out),
            "model": str(self.out / "model.zip"),
            "best_model": str(self.out / "best_model.zip"),
            "final": self.metrics[-1] if self.metrics else None,
            "best": max(self.metrics, key=validation_score) if self.metrics else None,
        }
        return result


def train(spec: RunSpec, progress: bool = True, on_start: Callable[[Run], None] | None = None) -> dict[str, Any]:
    """Train (or resume) the run ``spec`` to its last step; the final and best validation records.

    Raises:
        ValueError: For a bad spec or config, or an ``OUT`` that holds a different run.
    """
    run = Run(spec)
    if on_start is not None:
        on_start(run)
    return run.train(progress)


#: Every ``--algo`` of ``newtonpf train``: the SB3 runs, then imitation and the learned waypoints.
ALGOS = (*SB3_RUNS, "bc", "dagger", "waypoint")


def train_any(
    algo: str,
    env_id: str,
    seed: int,
    out: Path,
    steps: int | None = None,
    config: Path | None = None,
    n_envs: int | None = None,
    safety_filter: bool | str = False,
    eval_freq: int | None = None,
    eval_episodes: int = 50,
    torch_threads: int = 1,
    init: Path | None = None,
    progress: bool = True,
    reverse_starts: float = 0.0,
    filter_penalty: float = 0.0,
    keep_checkpoints: bool = False,
) -> dict[str, Any]:
    """Train (or resume) any algorithm of :data:`ALGOS`, as ``newtonpf train`` does; the run's result.

    The result holds ``"out"``, ``"model"`` and, except for ``waypoint``, ``"best_model"``, plus the
    ``"final"`` and ``"best"`` validation records.

    Raises:
        ValueError: For an unknown ``algo``, an option the algorithm does not take (``waypoint`` reads its
            budget from its config: no ``steps``; imitation validates every round: no ``n_envs``,
            ``safety_filter``, ``eval_freq``, ``init``, ``reverse_starts``, ``filter_penalty`` or
            ``keep_checkpoints``), or a bad spec.
    """
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {', '.join(ALGOS)}, got {algo!r}")
    if algo in ("waypoint", "bc", "dagger"):
        # The options that only the SB3 runs take, named as the command line names them.
        given = {
            "--n-envs": n_envs is not None,
            "--safety-filter": bool(safety_filter),
            "--eval-freq": eval_freq is not None,
            "--init": init is not None,
            "--reverse-starts": bool(reverse_starts),
            "--filter-penalty": bool(filter_penalty),
            "--keep-checkpoints": keep_checkpoints,
            "--steps": algo == "waypoint" and steps is not None,
        }
        refused = [name for name, set_ in given.items() if set_]
        if refused:
            why = "reads n_scenes from its config" if algo == "waypoint" else "validates every round"
            named = refused[0] if len(refused) == 1 else f"{', '.join(refused[:-1])} and {refused[-1]}"
            verb = "is" if len(refused) == 1 else "are"
            raise ValueError(f"{named} {verb} for RL; {algo} {why}")
    if algo == "waypoint":
        from agents.waypoints import train_waypoints

        return train_waypoints(env_id, seed, out, config, eval_episodes, progress)
    if algo in ("bc", "dagger"):
        from agents.imitation import ImitationSpec, train_imitation

        return train_imitation(ImitationSpec(algo, env_id, seed, out, steps, config, eval_episodes, torch_threads), progress)
    spec = RunSpec(
        algo,
        env_id,
        seed,
        out,
        steps=steps,
        config=config,
        n_envs=n_envs,
        safety_filter=safety_filter,
        eval_freq=eval_freq,
        eval_episodes=eval_episodes,
        torch_threads=torch_threads,
        init=init,
        reverse_starts=reverse_starts,
        filter_penalty=filter_penalty,
        keep_checkpoints=keep_checkpoints,
    )
    return train(spec, progress=progress)
