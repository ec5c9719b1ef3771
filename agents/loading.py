"""Load a trained stable-baselines3 agent from its ``.zip``, for ``newtonpf eval --agent``.

SB3 needs the algorithm's class to load a model, and its zip does not name the
algorithm outright. :func:`infer_algorithm` reads it from the saved ``data``:
the policy's module names SAC and TD3 (``stable_baselines3.sac.policies``, ...),
and PPO is the on-policy algorithm with a ``clip_range``. ``ALGO:PATH`` (for
example ``sac:runs/agent.zip``) names it explicitly, and ``pretrained:NAME`` loads
one of the agents shipped in ``agents/pretrained/NAME/``. An ensemble of imitation
learners (:mod:`agents.ensemble`) is one zip too, and loads as an
:class:`~agents.ensemble.EnsemblePolicy`.

**Agent card.** An agent that acts through a wrapper (a residual on the expert)
is not a plain policy of the env: ``newtonpf train`` writes ``agent.json``
beside its zips, naming the algorithm, the env and the wrapper
(:func:`write_agent_card`), and the evaluator wraps the env the same way
(:func:`read_agent_card`).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

from agents.zoo_config import WrapperSpec

#: The algorithms an agent may come from, by name; their classes are imported on use (torch is an extra).
ALGORITHMS = ("ppo", "sac", "td3")
#: The shipped agents, one folder each: model.zip, agent.json, MODEL_CARD.md.
PRETRAINED_DIR = Path(__file__).parent / "pretrained"
AGENT_CARD = "agent.json"


def write_agent_card(
    folder: Path, algorithm: str, env_id: str, env_wrapper: WrapperSpec, env_kwargs: dict[str, Any] | None = None
) -> Path:
    """Write ``folder/agent.json``: what an evaluator needs beyond the zip.

    That is the algorithm, the env id, its kwargs and its wrappers, the last as the config writes them
    (:data:`~agents.zoo_config.WrapperSpec`).
    """
    path = folder / AGENT_CARD
    card = {"algorithm": algorithm, "env_id": env_id, "env_wrapper": env_wrapper, "env_kwargs": dict(env_kwargs or {})}
    path.write_text(json.dumps(card, indent=2) + "\n")
    return path


def pretrained_names() -> list[str]:
    """The names ``pretrained:NAME`` accepts."""
    return sorted(p.name for p in PRETRAINED_DIR.iterdir() if (p / "model.zip").is_file()) if PRETRAINED_DIR.is_dir() else []


def resolve_agent(spec: str) -> tuple[str | None, Path]:
    """The algorithm named in ``spec`` (or ``None``) and the zip it points at.

    Raises:
        ValueError: For an unknown ``pretrained:NAME`` or a missing file.
    """
    name, separator, rest = spec.partition(":")
    if separator and name == "pretrained":
        if rest not in pretrained_names():
            raise ValueError(f"no pretrained agent {rest!r}; shipped: {', '.join(pretrained_names()) or 'none'}")
        return None, PRETRAINED_DIR / rest / "model.zip"
    algorithm, path = (name.lower(), Path(rest)) if separator and name.lower() in ALGORITHMS else (None, Path(spec))
    if not path.is_file():
        raise ValueError(f"--agent {str(path)!r} is not a file")
    return algorithm, path


def read_agent_card(spec: str) -> dict[str, Any]:
    """The agent card beside the zip ``spec`` names (``{}`` if there is none)."""
    _, path = resolve_agent(spec)
    card = path.parent / AGENT_CARD
    return dict(json.loads(card.read_text())) if card.is_file() else {}


def algorithm_class(name: str) -> Any:
    """The stable-baselines3 class of the algorithm ``name``: ``"ppo"``, ``"sac"`` or ``"td3"``."""
    import stable_baselines3

    return {"ppo": stable_baselines3.PPO, "sac": stable_baselines3.SAC, "td3": stable_baselines3.TD3}[name]


def infer_algorithm(path: Path) -> str:
    """The algorithm (one of :data:`ALGORITHMS`) that saved the SB3 model at ``path``, or ``"ensemble"`` for an ensemble.

    Raises:
        ValueError: If ``path`` is not an SB3 zip, or its algorithm is not one of ours.
    """
    from agents.ensemble import ENSEMBLE_ALGORITHM, is_ensemble

    if is_ensemble(path):
        return ENSEMBLE_ALGORITHM
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (OSError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as error:
        raise ValueError(f"--agent {str(path)!r} is not a stable-baselines3 model zip ({error})") from error
    module = str(data.get("policy_class", {}).get("__module__", ""))
    for name in ("sac", "td3"):
        if f"stable_baselines3.{name}." in module:
            return name
    if "clip_range" in data:
        return "ppo"
    raise ValueError(
        f"cannot tell which algorithm saved {str(path)!r} (policy module {module!r}); "
        f"name it as ALGO:PATH, ALGO one of {ALGORITHMS}"
    )


def load_agent(spec: str, env: Any = None) -> tuple[str, Any]:
    """The SB3 model named by ``spec`` (``PATH`` or ``ALGO:PATH``) and its algorithm's name.

    A waypoint agent loads as its :class:`~agents.waypoints.LearnedWaypointPolicy` and an ensemble as its
    :class:`~agents.ensemble.EnsemblePolicy`: both have SB3's ``predict``.

    It sets torch to one thread for the whole process. A forward pass of batch 1 gains nothing from more, and
    torch's default, a thread per core, slows every decision once a second such process shares the cores: two
    evaluations side by side on the 2-core CI machine took a median of 11 ms per action each, and 0.3 ms on one
    thread, with the same actions.

    Args:
        spec: A model zip, optionally prefixed by its algorithm, or ``pretrained:NAME``.
        env: Passed to SB3's ``load`` (it checks the spaces); ``None`` to skip.

    Raises:
        ValueError: If the file is missing, not an SB3 zip, or of another algorithm.
    """
    algorithm, path = resolve_agent(spec)
    from agents.ensemble import ENSEMBLE_ALGORITHM, is_ensemble

    if algorithm is not None and is_ensemble(path):
        raise ValueError(f"{str(path)!r} is an ensemble's zip, not a {algorithm} model: name it without {algorithm}:")
    algorithm = algorithm or read_agent_card(spec).get("algorithm") or infer_algorithm(path)
    import torch

    torch.set_num_threads(1)
    if algorithm == "waypoint":
        from agents.waypoints import load_waypoint_policy

        if env is None:
            raise ValueError("a waypoint agent acts through the Newton controller: load it with its env")
        return algorithm, load_waypoint_policy(path, env)
    if algorithm == ENSEMBLE_ALGORITHM:
        from agents.ensemble import load_ensemble

        return algorithm, load_ensemble(path, env)
    model = algorithm_class(algorithm).load(path, env=env, device="cpu")
    return algorithm, model
