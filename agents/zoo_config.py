"""Hyperparameters as data, in rl-baselines3-zoo's YAML format.

One file per algorithm in ``agents/configs/`` (``ppo.yml``, ``sac.yml``, ...), each a
mapping from env id to that algorithm's settings, exactly as the zoo reads them,
so that its trainer runs on the same files::

    python -m rl_zoo3.train --algo ppo --env NewtonPF/PlanarReach-v1 \\
        --gym-packages gym_newtonpf -conf agents/configs/ppo.yml

The zoo's conventions kept here: ``n_timesteps``, ``n_envs``, ``policy``
(``MultiInputPolicy``, since the observation is a ``Dict``), schedules written
``lin_<initial value>``, ``train_freq`` as a list, ``policy_kwargs``,
``replay_buffer_class`` and ``replay_buffer_kwargs`` as Python expressions in a
string, ``env_kwargs``, and ``env_wrapper`` as the zoo writes it (:data:`WrapperSpec`: a dotted
class name, a one-key mapping from one to its keyword arguments, or a list of those). Anything
else is passed to the algorithm's constructor. ``normalize`` (VecNormalize) is
the one zoo key :func:`resolve` refuses: a normalised agent would need its
statistics beside it wherever it is scored.
"""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeAlias

#: Where the shipped hyperparameter files live.
CONFIG_DIR = Path(__file__).parent / "configs"

#: Keys the zoo handles itself, not passed to the algorithm.
_RUN_KEYS = ("n_timesteps", "n_envs", "env_kwargs", "env_wrapper")

#: A config's ``env_wrapper``, in rl-baselines3-zoo's forms: a dotted class name, a one-key mapping from a
#: dotted name to its keyword arguments, or a list of those, applied in order (the first wraps the env itself);
#: ``None`` for none. For example ``[gym_newtonpf.end_effector_action.EndEffectorShapeTowardGoal,
#: {gym_newtonpf.discounted_shaping.DiscountedShaping: {gamma: 0.99}}]``. It is kept as written (plain
#: strings, lists and mappings), so that a run's ``config.json`` and agent card hold it as JSON; so a class
#: object, which only the zoo's Python configs can give, is not taken.
WrapperSpec: TypeAlias = str | dict[str, dict[str, Any]] | list[str | dict[str, dict[str, Any]]] | None


@dataclass(frozen=True)
class ZooHyperparams:
    """One env's settings from a zoo file, resolved to Python objects.

    Attributes:
        n_timesteps: Total env steps (all envs together) the file asks for.
        n_envs: Parallel environments.
        env_kwargs: Keyword arguments for ``gym.make``.
        env_wrapper: The wrappers applied to each env (:data:`WrapperSpec`), as the file writes them.
        model_kwargs: Everything else, ready for the algorithm's constructor
            (``policy`` included; strings already evaluated).
        raw: The entry as the file has it, for the run's saved config.
    """

    n_timesteps: int
    n_envs: int
    env_kwargs: dict[str, Any]
    env_wrapper: WrapperSpec
    model_kwargs: dict[str, Any]
    raw: dict[str, Any] = field(repr=False)


def config_path(name: str) -> Path:
    """The shipped file ``agents/configs/<name>.yml``."""
    return CONFIG_DIR / f"{name}.yml"


def read_entry(path: Path, env_id: str) -> dict[str, Any]:
    """The raw entry for ``env_id`` in the zoo file at ``path`` (or its ``default`` entry).

    Raises:
        ValueError: If the file is missing, not a mapping, or has no entry for ``env_id``.
    """
    import yaml  # with the [rl] extra, like everything that trains

    if not path.is_file():
        raise ValueError(f"config {str(path)!r} is not a file")
    with path.open() as stream:
        document = yaml.safe_load(stream)
    if not isinstance(document, dict):
        raise ValueError(f"config {str(path)!r} must map env ids to hyperparameters, got {type(document).__name__}")
    entry = document.get(env_id, document.get("default"))
    if entry is None:
        raise ValueError(
            f"config {str(path)!r} has no entry for {env_id!r} (nor 'default'); it has {', '.join(map(str, document))}"
        )
    if not isinstance(entry, dict):
        raise ValueError(f"config {str(path)!r}: the entry for {env_id!r} must be a mapping, got {entry!r}")
    return dict(entry)


def _evaluate(key: str, expression: str) -> Any:
    # The zoo evaluates these strings with Python's eval; the names they may use are given here, nothing else.
    # importlib is among them because it is among the zoo's: a class of ours reaches the zoo's eval only as
    # importlib.import_module("agents.features").StandardizedExtractor.
    import torch.nn as nn
    from stable_baselines3 import HerReplayBuffer

    from agents.features import StandardizedExtractor
    from agents.proximity_features import ProximityExtractor

    names = {
        "dict": dict,
        "importlib": importlib,
        "list": list,
        "tuple": tuple,
        "nn": nn,
        "HerReplayBuffer": HerReplayBuffer,
        "StandardizedExtractor": StandardizedExtractor,
        "ProximityExtractor": ProximityExtractor,
    }
    try:
        return eval(expression, {"__builtins__": {}}, names)
    except Exception as error:
        raise ValueError(f"cannot evaluate {key}: {expression!r} ({error})") from error


def _schedule(key: str, value: Any) -> Any:
    if isinstance(value, str):
        kind, _, initial = value.partition("_")
        if kind != "lin":
            raise ValueError(f"{key}: schedules are written lin_<value>, got {value!r}")
        start = float(initial)
        # SB3 passes the remaining progress, 1 at the start and 0 at the end.
        return lambda progress_remaining: progress_remaining * start
    return value


def load_class(dotted: str) -> Any:
    """The object named ``package.module.Name``.

    Raises:
        ValueError: If ``dotted`` is not such a name, or does not import.
    """
    if not isinstance(dotted, str) or not all(dotted.split(".")) or "." not in dotted:
        raise ValueError(f"expected a dotted name package.module.Class, got {dotted!r}")
    module, _, name = dotted.rpartition(".")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as error:
        raise ValueError(f"cannot import {dotted!r} ({error})") from error


def wrapper_chain(spec: WrapperSpec) -> list[tuple[str, dict[str, Any]]]:
    """The wrappers that ``spec`` names, innermost first, each with its keyword arguments (``[]`` for ``None``).

    Raises:
        ValueError: If ``spec`` is not of a :data:`WrapperSpec` form, naming the part that is not.
    """
    if spec is None:
        return []
    chain = []
    for item in spec if isinstance(spec, list) else [spec]:
        name: object
        kwargs: object
        if isinstance(item, str):
            name, kwargs = item, {}
        elif isinstance(item, dict) and len(item) == 1:
            ((name, kwargs),) = item.items()
        else:
            raise ValueError(
                f"env_wrapper: each wrapper is a dotted class name or a one-key mapping {{name: {{keyword: value}}}}, "
                f"got {item!r}"
            )
        if not isinstance(name, str):  # its form is checked where it is loaded (load_class)
            raise ValueError(f"env_wrapper: expected a dotted name package.module.Class, got {name!r}")
        # The zoo calls Class(env, **kwargs): anything but a mapping of names (a bare "Class:" in YAML is None)
        # would fail there, so it is refused here too, and the file stays one that both trainers run.
        if not isinstance(kwargs, dict) or not all(isinstance(key, str) for key in kwargs):
            raise ValueError(f"env_wrapper: the keyword arguments of {name} must be a mapping of names, got {kwargs!r}")
        chain.append((name, dict(kwargs)))
    return chain


def check_wrappers(spec: WrapperSpec) -> list[tuple[Any, dict[str, Any]]]:
    """The classes that ``spec`` names, innermost first, each with the keyword arguments it will be called with.

    Everything a config can get wrong about its wrappers is refused here, before a run writes anything:
    the form, a class that does not import, and keyword arguments that do not fit the class.

    Args:
        spec: A config's ``env_wrapper`` (:data:`WrapperSpec`).

    Returns:
        ``(class, keyword arguments)`` for each wrapper, innermost first.

    Raises:
        ValueError: Naming the bad part, and for a bad keyword the class's parameters.
    """
    checked = []
    for name, kwargs in wrapper_chain(spec):
        wrapper = load_class(name)
        try:
            signature = inspect.signature(wrapper)
        except (TypeError, ValueError) as error:
            raise ValueError(f"env_wrapper {name!r} is not a class that takes an env ({error})") from error
        try:
            signature.bind(None, **kwargs)  # None stands for the env, the one positional argument
        except TypeError as error:
            parameters = ", ".join(list(signature.parameters)[1:]) or "nothing"
            raise ValueError(
                f"env_wrapper {name} cannot be called with the keyword arguments {kwargs!r} ({error}); beside the env it takes "
                f"{parameters}"
            ) from error
        checked.append((wrapper, kwargs))
    return checked


def apply_wrappers(env: Any, spec: WrapperSpec) -> Any:
    """``env`` inside every wrapper ``spec`` names, in order, as the zoo's ``get_wrapper_class`` applies them.

    Args:
        env: The env to wrap (a ``gym.Env``).
        spec: A config's ``env_wrapper`` (:data:`WrapperSpec`).

    Returns:
        The outermost wrapper, or ``env`` itself for ``None`` or ``[]``.

    Raises:
        ValueError: As :func:`check_wrappers`.
    """
    for wrapper, kwargs in check_wrappers(spec):
        env = wrapper(env, **kwargs)
    return env


def resolve(entry: dict[str, Any]) -> ZooHyperparams:
    """The zoo entry ``entry`` as Python objects (:class:`ZooHyperparams`).

    Raises:
        ValueError: For ``normalize``, a missing ``policy``, a value the zoo would not accept, or a wrapper
            :func:`check_wrappers` refuses.
    """
    if entry.get("normalize"):
        raise ValueError("normalize (VecNormalize) is not supported: the agent would need its statistics wherever it is scored")
    model_kwargs = {key: value for key, value in entry.items() if key not in (*_RUN_KEYS, "normalize")}
    if "policy" not in model_kwargs:
        raise ValueError("every entry needs a policy (MultiInputPolicy: the observation is a Dict)")
    for key in ("policy_kwargs", "replay_buffer_class", "replay_buffer_kwargs"):
        if isinstance(model_kwargs.get(key), str):
            model_kwargs[key] = _evaluate(key, model_kwargs[key])
    for key in ("learning_rate", "clip_range"):
        if key in model_kwargs:
            model_kwargs[key] = _schedule(key, model_kwargs[key])
    if isinstance(model_kwargs.get("train_freq"), list):
        model_kwargs["train_freq"] = tuple(model_kwargs["train_freq"])
    if "n_timesteps" not in entry:
        raise ValueError("every entry needs n_timesteps")
    n_envs = int(entry.get("n_envs", 1))
    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs}")
    env_kwargs = entry.get("env_kwargs") or {}
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"env_kwargs must be a mapping, got {env_kwargs!r}")
    wrapper = entry.get("env_wrapper")
    check_wrappers(wrapper)  # refused here, before a run writes its folder, rather than when its first env is made
    return ZooHyperparams(int(float(entry["n_timesteps"])), n_envs, dict(env_kwargs), wrapper, model_kwargs, dict(entry))
