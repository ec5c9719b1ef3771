"""Learned waypoints: the lookahead's search amortised into one forward pass; Newton executes.

The lookahead expert (:mod:`controllers.lookahead`) tries the direct route and
then up to 16 random waypoints in its model, one model run of up to 300
controller steps each, and takes the first that reaches the goal: a median of
a few milliseconds per episode, but half a second in the scenes where it tries
them all. :class:`LearnedWaypointPolicy` instead draws the same candidates,
scores them all with a small network in one batched forward pass, and hands
the best to the reactive Newton controller
(:class:`~controllers.waypoint.WaypointController`), which executes it tick by
tick, bounded and damped as the expert always is. It never runs the model.

**The scorer** :math:`f_\\theta(s, c) \\in \\mathbb R` is an MLP on the scene
:math:`s` (goal, start configuration and the padded obstacle set of
:mod:`gym_newtonpf.obstacle_list`) and a candidate :math:`c` (a waypoint's
position and a flag for the direct route, whose position is the goal's, with the
geometry of its route: :func:`route_geometry`). It is
trained by logistic regression on the lookahead's own model runs: for every
training scene, the direct route and every candidate are run in the model
(:func:`route_outcomes`) and labelled by whether they reach the goal without a
collision. That is more than the lookahead's choice (the first success) and
costs the same kind of model runs. A tenth of the scenes is held out of the fit
to measure how often its pick reaches the goal (:func:`pick_quality`).

Not done: refining the scorer by RL in the env. The model's outcome of a
route is the env's up to float rounding (README, "More training scenes", on the
joint-limit kick that once parted them), so a bandit on the env's outcomes would add
scenes, not a new signal (four times the scenes, 8,000, lifted validation success
by 1.0 to 2.4 points: same section); the dense return would be one.

**Candidates at run time** come from :func:`~controllers.lookahead.sample_waypoints`
with :meth:`~gym_newtonpf.expert.ControllerPolicy.waypoint_rng`, so each scene
gets its own, the same every time; ``act_candidates`` of them (64), more than
the 16 of each training scene, since scoring one more costs almost nothing.
The direct route is taken unless a waypoint scores higher.

**An ensemble** (config key ``ensemble``, :class:`ScorerEnsemble`) trains
several scorers, each on its own training scenes and with its own seed, in
parallel processes, and scores a candidate by the mean of their logits. Two
beat one by about 2 points of validation success on medium and on hard, and
a third one 1.2 more on medium only (README, "The hybrid: learned waypoints"),
for one more forward pass each at the first action.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm.auto import tqdm

from agents.seeds import TRAINING_SEEDS, VALIDATION_SEED, check_validation_episodes, member_seeds
from agents.side_by_side import MEMBERS_DIR, run_side_by_side
from agents.training import _write_json, make_training_env, open_run_folder, validation_record
from agents.zoo_config import config_path, read_entry
from controllers._validation import check_positive_int
from controllers.controller import Controller
from controllers.field import PotentialField
from controllers.kinematics import forward_kinematics
from controllers.lookahead import sample_waypoints
from controllers.planner import plan
from controllers.waypoint import WaypointController
from gym_newtonpf.expert import DEFAULT_GAINS, ControllerPolicy
from gym_newtonpf.obstacle_list import encode_obstacles

#: Candidate features: position x, y, z [m] and 1 for the direct route (0 for a waypoint).
CANDIDATE_FEATURES = 4
#: The waypoint counts as passed within this distance [m] (the lookahead's).
SWITCH_RADIUS = 0.1


def scene_features(field: PotentialField, q0: NDArray[np.float64], slots: int) -> NDArray[np.float32]:
    """``(3 + n + 5 slots,)``: the goal [m], the start [rad] and the padded obstacle set."""
    return np.concatenate([field.goal, q0, encode_obstacles(field.obstacles, slots).ravel()]).astype(np.float32)


#: Clearance reported when a scene has no obstacles [m].
NO_OBSTACLE_CLEARANCE = 10.0


def _segment_clearance(a: NDArray[np.float64], b: NDArray[np.float64], obstacles: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(m,)``: the least distance from segment ``a[i]``-``b[i]`` to the surface of row ``i``'s obstacles [m]."""
    ab = b - a
    length2 = np.maximum((ab * ab).sum(axis=1), 1e-12)
    t = np.clip(np.einsum("mkj,mj->mk", obstacles[:, :, :3] - a[:, None], ab) / length2[:, None], 0.0, 1.0)
    closest = a[:, None] + t[..., None] * ab[:, None]
    gaps = np.linalg.norm(obstacles[:, :, :3] - closest, axis=2) - obstacles[:, :, 3]
    return np.where(obstacles[:, :, 4] > 0, gaps, NO_OBSTACLE_CLEARANCE).min(axis=1)


def route_geometry(
    scenes: NDArray[np.float32], candidates: NDArray[np.float32], ee0: NDArray[np.float64], slots: int
) -> NDArray[np.float32]:
    """``(m, 5 + 3 slots)``: the geometry of each candidate's route, which the scorer sees beside the raw features.

    Per row: the waypoint's distance to the goal; the clearance [m] of the waypoint
    itself, of the straight lines waypoint-goal, start-waypoint and start-goal (the
    start being the end effector's start position ``ee0``, ``(m, 3)``) from the
    obstacles' bounding spheres; then every obstacle's centre relative to the waypoint
    (zero for padding). A line through an obstacle has a negative clearance.
    """
    goal = scenes[:, :3].astype(np.float64)
    obstacles = scenes[:, -5 * slots :].reshape(len(scenes), slots, 5).astype(np.float64)
    waypoint = candidates[:, :3].astype(np.float64)
    columns = [
        np.linalg.norm(waypoint - goal, axis=1),
        _segment_clearance(waypoint, waypoint, obstacles),
        _segment_clearance(waypoint, goal, obstacles),
        _segment_clearance(ee0, waypoint, obstacles),
        _segment_clearance(ee0, goal, obstacles),
    ]
    relative = (obstacles[:, :, :3] - waypoint[:, None]) * (obstacles[:, :, 4:5] > 0)
    return np.hstack([np.stack(columns, axis=1), relative.reshape(len(scenes), -1)]).astype(np.float32)


def scorer_candidates(
    scenes: NDArray[np.float32], candidates: NDArray[np.float32], ee0: NDArray[np.float64], slots: int
) -> NDArray[np.float32]:
    """The scorer's candidate input: the raw features (:func:`candidate_features`) and :func:`route_geometry`."""
    return np.hstack([candidates, route_geometry(scenes, candidates, ee0, slots)])


def candidate_dim(slots: int) -> int:
    """Width of :func:`scorer_candidates`' rows."""
    return CANDIDATE_FEATURES + 5 + 3 * slots


def candidate_features(field: PotentialField, waypoints: NDArray[np.float64]) -> NDArray[np.float32]:
    """``(1 + k, 4)``: the direct route (at the goal, flagged) then each waypoint."""
    direct = np.r_[field.goal, 1.0]
    rows = np.hstack([waypoints, np.zeros((len(waypoints), 1))])
    return np.vstack([direct, rows]).astype(np.float32)


def make_route(policy: ControllerPolicy, field: PotentialField, waypoint: NDArray[np.float64] | None) -> Controller:
    """The expert's controller on ``field``, by way of ``waypoint`` (``None``: direct), as the lookahead builds it."""
    if waypoint is None:
        return policy.make_controller(field)
    return WaypointController(field, waypoint, policy.make_controller, SWITCH_RADIUS, max(1, policy.horizon // 2))


def route_outcomes(policy: ControllerPolicy, field: PotentialField, q0: NDArray[np.float64], n_candidates: int) -> dict[str, Any]:
    """Every candidate of one scene run in the model: features, and whether each reaches the goal safely."""
    waypoints = sample_waypoints(field, n_candidates, policy.waypoint_rng(field))
    reached = []
    for waypoint in [None, *waypoints]:
        result = plan(make_route(policy, field, waypoint), q0, tolerance=policy.tolerance, max_iterations=policy.horizon)
        reached.append(bool(result.reached and not result.collided))
    return {"candidates": candidate_features(field, waypoints), "reached": np.array(reached)}


class Scorer:
    """The MLP :math:`f_\\theta(s, c)` (module docstring), with its sizes, saved and loaded as one file."""

    def __init__(self, scene_dim: int, candidate_dim: int, hidden: Sequence[int] = (256, 256), seed: int = 0) -> None:
        import torch

        torch.manual_seed(seed)
        layers: list[Any] = []
        width = scene_dim + candidate_dim
        for size in hidden:
            layers += [torch.nn.Linear(width, size), torch.nn.ReLU()]
            width = size
        layers.append(torch.nn.Linear(width, 1))
        self.net = torch.nn.Sequential(*layers)
        self.scene_dim, self.candidate_dim, self.hidden = scene_dim, candidate_dim, tuple(int(h) for h in hidden)

    def logits(self, scenes: Any, candidates: Any) -> Any:
        import torch

        return self.net(torch.cat([scenes, candidates], dim=-1)).squeeze(-1)

    def score(self, scene: NDArray[np.float32], candidates: NDArray[np.float32]) -> NDArray[np.float32]:
        """``(k,)`` logits of ``candidates`` (``(k, candidate_dim)``, :func:`scorer_candidates`) in ``scene``: one pass."""
        import torch

        with torch.no_grad():
            scenes = torch.as_tensor(scene).expand(len(candidates), -1)
            return self.logits(scenes, torch.as_tensor(candidates)).numpy()

    @property
    def sizes(self) -> dict[str, Any]:
        """The sizes a saved file holds, from which :meth:`from_state` rebuilds the network."""
        return {"scene_dim": self.scene_dim, "candidate_dim": self.candidate_dim, "hidden": self.hidden}

    def save(self, path: Path, extra: dict[str, Any]) -> None:
        """Write the weights, the sizes and ``extra`` (how the policy uses it: :func:`load_waypoint_policy`) to ``path``."""
        _save_document(path, {"state_dict": self.net.state_dict(), **self.sizes, **extra})

    @classmethod
    def from_state(cls, document: dict[str, Any], state_dict: dict[str, Any]) -> Scorer:
        """The scorer of the sizes in ``document`` (as :meth:`save` writes them) with the weights ``state_dict``."""
        scorer = cls(int(document["scene_dim"]), int(document["candidate_dim"]), document["hidden"])
        scorer.net.load_state_dict(state_dict)
        scorer.net.eval()
        return scorer

    @classmethod
    def load(cls, path: Path) -> tuple[Scorer, dict[str, Any]]:
        """The scorer :meth:`save` wrote at ``path`` and the whole saved document."""
        import torch

        document = torch.load(path, weights_only=True)
        return cls.from_state(document, document["state_dict"]), document


class ScorerEnsemble:
    """Several :class:`Scorer` of the same sizes; a candidate's score is the mean of their logits.

    Args:
        members: The scorers, at least one.
        seeds: The training seed of each (recorded in the saved file).

    Raises:
        ValueError: For no members, members of different sizes, or a seed count that differs.
    """

    def __init__(self, members: Sequence[Scorer], seeds: Sequence[int]) -> None:
        if not members or len(seeds) != len(members):
            raise ValueError(f"an ensemble needs at least one scorer and a seed for each, got {len(members)} and {len(seeds)}")
        sizes = {(m.scene_dim, m.candidate_dim, m.hidden) for m in members}  # hashable, unlike Scorer.sizes
        if len(sizes) != 1:
            raise ValueError(f"the ensemble's scorers differ in their sizes (scene, candidate, hidden): {sorted(sizes)}")
        self.members, self.seeds = list(members), [int(seed) for seed in seeds]

    def score(self, scene: NDArray[np.float32], candidates: NDArray[np.float32]) -> NDArray[np.float32]:
        """``(k,)``: the members' mean logit of each candidate (:meth:`Scorer.score`), one pass per member."""
        return np.mean([member.score(scene, candidates) for member in self.members], axis=0).astype(np.float32)

    def save(self, path: Path, extra: dict[str, Any]) -> None:
        """Write every member's weights, their seeds, the sizes and ``extra`` (as :meth:`Scorer.save`) to ``path``."""
        members = [member.net.state_dict() for member in self.members]
        _save_document(path, {"members": members, "member_seeds": self.seeds, **self.members[0].sizes, **extra})


def _save_document(path: Path, document: dict[str, Any]) -> None:
    """``torch.save`` by way of a partial file, so that a kill mid-save leaves the old file whole."""
    import torch

    partial = path.with_name(path.name + ".partial")
    torch.save(document, partial)
    partial.replace(path)


def load_scorer(path: Path) -> tuple[Scorer | ScorerEnsemble, dict[str, Any]]:
    """The scorer or ensemble saved at ``path`` (by :meth:`Scorer.save` or :meth:`ScorerEnsemble.save`), and its document."""
    import torch

    document = torch.load(path, weights_only=True)
    if "members" in document:
        if "member_seeds" not in document:
            raise ValueError(f"{path} holds an ensemble's scorers without their member_seeds")
        members = [Scorer.from_state(document, state) for state in document["members"]]
        return ScorerEnsemble(members, document["member_seeds"]), document
    return Scorer.from_state(document, document["state_dict"]), document


class LearnedWaypointPolicy(ControllerPolicy):
    """The reactive Newton expert heading first for the waypoint the scorer picks (module docstring).

    Args:
        env: The env it acts in (single or vectorised), as for :class:`ControllerPolicy`.
        scorer: The trained :class:`Scorer` or :class:`ScorerEnsemble`.
        n_candidates: Waypoints drawn per scene.
        obstacle_slots: The padded set's size the scorer was trained with.
        gains: The Newton controller's gains.
        seed: Seeds the candidates with each scene's goal.
    """

    def __init__(
        self,
        env: Any,
        scorer: Scorer | ScorerEnsemble,
        n_candidates: int,
        obstacle_slots: int,
        gains: str = DEFAULT_GAINS,
        seed: int = 0,
    ) -> None:
        super().__init__(env, "newton", lookahead=check_positive_int("n_candidates", n_candidates), seed=seed, gains=gains)
        self.scorer = scorer
        self.obstacle_slots = check_positive_int("obstacle_slots", obstacle_slots)
        #: Per environment, the waypoint of the current episode (``None``: direct).
        self.chosen: list[NDArray[np.float64] | None] = []

    def _plan(self, field: PotentialField, q: NDArray[np.float64], horizon: int) -> tuple[Controller, None]:
        waypoints = sample_waypoints(field, self.lookahead, self.waypoint_rng(field))
        scene = scene_features(field, q, self.obstacle_slots)
        raw = candidate_features(field, waypoints)
        ee0 = np.repeat(forward_kinematics(field.chain, q).ee_position[None], len(raw), axis=0)
        candidates = scorer_candidates(np.repeat(scene[None], len(raw), axis=0), raw, ee0, self.obstacle_slots)
        scores = self.scorer.score(scene, candidates)
        best = int(np.argmax(scores))  # the first maximum: the direct route on a tie
        waypoint = None if best == 0 else waypoints[best - 1]
        self.chosen.append(waypoint)
        return make_route(self, field, waypoint), None


def load_waypoint_policy(path: Path, env: Any) -> LearnedWaypointPolicy:
    """The policy saved at ``path`` by :func:`train_waypoints`, acting in ``env``."""
    scorer, document = load_scorer(path)
    return LearnedWaypointPolicy(env, scorer, int(document["n_candidates"]), int(document["obstacle_slots"]), document["gains"])


@dataclass(frozen=True)
class WaypointConfig:
    """One env's entry of ``agents/configs/waypoint.yml``.

    Attributes:
        n_scenes: Training scenes whose candidates are run in the model.
        n_candidates: Waypoints per training scene run in the model (the lookahead's 16).
        act_candidates: Waypoints the policy draws and scores per episode. The scorer rates
            each candidate on its own, so it may see more than it trained with: on 100
            validation episodes 64 gave 89 % (medium) and 79 % (hard) against 86 % and
            75 % with 16, for a first action of milliseconds.
        obstacle_slots: Size of the padded obstacle set the scorer sees.
        epochs: Passes over the outcomes.
        batch_size: Candidates per gradient step.
        learning_rate: Adam's step size.
        hidden: The MLP's hidden widths.
        gains: The Newton controller's gains.
        ensemble: Scorers to train and average (:class:`ScorerEnsemble`), member ``i`` of
            ``newtonpf train --seed S`` with seed ``ensemble * S + i``, so that the members
            of two seeds never share one, each on its own ``n_scenes`` training scenes and in
            its own process, side by side. 1: a single scorer.
    """

    n_scenes: int
    n_candidates: int = 16
    act_candidates: int = 64
    obstacle_slots: int = 16
    epochs: int = 50
    batch_size: int = 256
    learning_rate: float = 1e-3
    hidden: tuple[int, ...] = (256, 256)
    gains: str = DEFAULT_GAINS
    ensemble: int = 1

    @classmethod
    def from_entry(cls, entry: dict[str, Any]) -> WaypointConfig:
        entry = {key: value for key, value in entry.items() if key != "policy"}
        unknown = sorted(set(entry) - set(cls.__dataclass_fields__))
        if unknown:
            raise ValueError(f"waypoint config: unknown keys {unknown}; valid: {', '.join(sorted(cls.__dataclass_fields__))}")
        if "n_scenes" not in entry:
            raise ValueError("waypoint config: missing key n_scenes")
        if "hidden" in entry:
            entry["hidden"] = tuple(int(h) for h in entry["hidden"])
        config = cls(**entry)
        for name in ("n_scenes", "n_candidates", "act_candidates", "obstacle_slots", "epochs", "batch_size", "ensemble"):
            check_positive_int(name, getattr(config, name))
        return config


def _fit(scorer: Scorer, scenes: NDArray[np.float32], candidates: NDArray[np.float32], labels: NDArray[np.float32],
         config: WaypointConfig, seed: int) -> float:  # fmt: skip
    import torch

    optimizer = torch.optim.Adam(scorer.net.parameters(), lr=config.learning_rate)
    rng = np.random.default_rng(seed)
    s, c, y = torch.as_tensor(scenes), torch.as_tensor(candidates), torch.as_tensor(labels)
    loss_sum, batches = 0.0, 0
    scorer.net.train()
    for _ in range(config.epochs):
        order = torch.as_tensor(rng.permutation(len(y)))
        loss_sum, batches = 0.0, 0
        for start in range(0, len(y), config.batch_size):
            index = order[start : start + config.batch_size]
            loss = torch.nn.functional.binary_cross_entropy_with_logits(scorer.logits(s[index], c[index]), y[index])
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            loss_sum, batches = loss_sum + loss.item(), batches + 1
    scorer.net.eval()
    return loss_sum / max(batches, 1)


#: Share of the training scenes held out of the fit, to measure the scorer's picks.
HELDOUT_SHARE = 0.1


def pick_quality(
    scorer: Scorer | ScorerEnsemble,
    scenes: NDArray[np.float32],
    candidates: NDArray[np.float32],
    labels: NDArray[np.float32],
    ids: NDArray[np.int64],
) -> dict[str, float]:
    """On held-out scenes, how often the route each strategy takes reaches the goal in the model.

    ``heldout_pick_reaches``: the scorer's pick; ``heldout_direct_reaches``: the direct route
    (the reactive expert); ``heldout_any_reaches``: some candidate (the lookahead's bound).
    """
    picked, direct, any_ = [], [], []
    for scene in np.unique(ids):
        rows = ids == scene
        scores = scorer.score(scenes[rows][0], candidates[rows])
        picked.append(labels[rows][int(np.argmax(scores))])
        direct.append(labels[rows][0])
        any_.append(labels[rows].max())
    return {
        "heldout_pick_reaches": float(np.mean(picked)),
        "heldout_direct_reaches": float(np.mean(direct)),
        "heldout_any_reaches": float(np.mean(any_)),
    }


#: Scenes per saved chunk of outcomes: an interruption loses at most this many.
CHUNK_SCENES = 50


def scenes_done(folder: Path, n_scenes: int | None = None) -> int:
    """Training scenes whose outcomes a waypoint run in ``folder`` has saved, its ensemble's members included.

    A run's last chunk may hold fewer than :data:`CHUNK_SCENES`: with its ``n_scenes`` given, each run
    counts at most that many.
    """
    runs = [folder, *sorted(folder.glob(f"{MEMBERS_DIR}/*"))]
    counts = [CHUNK_SCENES * len(list(run.glob("outcomes/scenes_*[0-9].npz"))) for run in runs]
    return sum(counts) if n_scenes is None else sum(min(count, n_scenes) for count in counts)


def _scene_seeds(seed: int, n_scenes: int) -> NDArray[np.int64]:
    """The training scenes of a scorer of seed ``seed``, in the order their outcomes are saved."""
    return np.random.default_rng([seed, 9]).integers(*TRAINING_SEEDS, size=n_scenes)


def train_waypoints(
    env_id: str, seed: int, out: Path, config_file: Path | None = None, eval_episodes: int = 50, progress: bool = True
) -> dict[str, Any]:
    """Run every candidate of ``n_scenes`` training scenes in the model, fit the scorer, validate; resumable.

    The outcomes are saved in chunks of :data:`CHUNK_SCENES` scenes under
    ``out/outcomes``; a rerun keeps every finished chunk. With ``ensemble`` > 1 in the
    config, each member is such a run, in ``out/members/seed_M`` (:func:`train_ensemble`).

    Raises:
        ValueError: For a ``seed`` that is not an integer >= 0, an ``eval_episodes`` outside 1 to the number
            of validation seeds, or a bad config.
    """
    check_positive_int("seed", seed, minimum=0)
    check_validation_episodes(eval_episodes)
    path = config_file if config_file is not None else config_path("waypoint")
    entry = read_entry(path, env_id)
    config = WaypointConfig.from_entry(entry)
    if config.ensemble > 1:
        return train_ensemble(env_id, seed, out, path, entry, eval_episodes, progress)
    return _train_scorer(env_id, seed, out, path, entry, eval_episodes, progress)


def _train_scorer(
    env_id: str, seed: int, out: Path, path: Path, entry: dict[str, Any], eval_episodes: int, progress: bool
) -> dict[str, Any]:
    """:func:`train_waypoints` of one scorer, with the config entry ``entry`` read from ``path``."""
    import torch

    torch.set_num_threads(1)  # agents.training's module docstring says why
    config = WaypointConfig.from_entry(entry)
    document = {"algo": "waypoint", "env_id": env_id, "seed": seed, "eval_episodes": eval_episodes, "hyperparams": entry}
    open_run_folder(out, {**document, "config_file": str(path)}, tuple(document))
    env = make_training_env(env_id, {}, None, False)
    policy = ControllerPolicy(env, "newton", lookahead=config.n_candidates, gains=config.gains, seed=seed)
    scene_seeds = _scene_seeds(seed, config.n_scenes)
    outcomes = out / "outcomes"
    outcomes.mkdir(exist_ok=True)
    bar = tqdm(total=config.n_scenes, desc=f"waypoint outcomes on {env_id}", unit="scene", disable=not progress)
    try:
        for first in range(0, config.n_scenes, CHUNK_SCENES):
            chunk = outcomes / f"scenes_{first:06d}.npz"
            seeds = scene_seeds[first : first + CHUNK_SCENES]
            if chunk.is_file():
                bar.update(len(seeds))
                continue
            scenes, candidates, reached = [], [], []
            chunk_start = time.perf_counter()
            for scene_seed in seeds:
                env.reset(seed=int(scene_seed))
                base: Any = env.unwrapped
                field = policy.expert_field(base.field)
                q0 = base.joint_angles
                result = route_outcomes(policy, field, q0, config.n_candidates)
                scenes.append(np.repeat(scene_features(field, q0, config.obstacle_slots)[None], len(result["reached"]), 0))
                candidates.append(result["candidates"])
                reached.append(result["reached"])
                bar.update(1)
            partial = chunk.with_name(chunk.name + ".partial.npz")
            arrays: dict[str, Any] = {
                "scenes": np.concatenate(scenes),
                "candidates": np.concatenate(candidates),
                "reached": np.concatenate(reached),
            }
            arrays["seconds"] = np.array(time.perf_counter() - chunk_start)  # so that a resumed run still knows the total
            np.savez(partial, **arrays)
            partial.replace(chunk)
    finally:
        bar.close()
    fit_start = time.perf_counter()
    data = _saved_outcomes(out, env, config.obstacle_slots)
    held = data["held"]
    scorer = Scorer(data["scenes"].shape[1], data["candidates"].shape[1], config.hidden, seed)
    loss = _fit(scorer, data["scenes"][~held], data["candidates"][~held], data["labels"][~held], config, seed)
    picks = pick_quality(scorer, data["scenes"][held], data["candidates"][held], data["labels"][held], data["ids"][held])
    scorer.save(out / "model.zip", _policy_settings(config))
    from agents.loading import write_agent_card

    write_agent_card(out, "waypoint", env_id, None)
    eval_env = make_training_env(env_id, {}, None, False)
    learned = LearnedWaypointPolicy(eval_env, scorer, config.act_candidates, config.obstacle_slots, config.gains, seed)
    record = {
        "scenes": int(config.n_scenes),
        "candidates": len(data["labels"]),
        "reachable_share": float(data["labels"].mean()),
        "train_loss": loss,
        "heldout_scenes": int(data["n_held"]),
        **picks,
        # The model runs of every chunk, whichever run made it, plus this run's fit and validation.
        "wall_s": round(data["outcomes_s"] + time.perf_counter() - fit_start, 1),
        "outcomes_s": round(data["outcomes_s"], 1),
        **validation_record(eval_env, learned, eval_episodes),
    }
    eval_env.close()
    env.close()
    _write_json(out / "metrics.json", [record])
    return {"out": str(out), "model": str(out / "model.zip"), "final": record, "best": record, "validation_seed": VALIDATION_SEED}


def _policy_settings(config: WaypointConfig) -> dict[str, Any]:
    """What a saved scorer's file holds besides its weights: how the policy draws and executes candidates."""
    return {"n_candidates": config.act_candidates, "obstacle_slots": config.obstacle_slots, "gains": config.gains}


def _saved_outcomes(out: Path, env: Any, slots: int) -> dict[str, Any]:
    """The outcomes of a run's chunks as the scorer fits them, with the held-out mask and the model runs' seconds.

    Scenes start at their direct-route row; the last :data:`HELDOUT_SHARE` of them is held out of the fit to
    measure the scorer's picks.
    """
    saved = [np.load(p) for p in sorted((out / "outcomes").glob("scenes_*.npz"))]
    scenes = np.concatenate([a["scenes"] for a in saved])
    raw = np.concatenate([a["candidates"] for a in saved])
    ids = np.cumsum(raw[:, 3] == 1.0) - 1
    n_held = max(1, int(HELDOUT_SHARE * (ids[-1] + 1)))
    return {
        "scenes": scenes,
        "candidates": scorer_candidates(scenes, raw, _start_positions(env, scenes), slots),
        "labels": np.concatenate([a["reached"] for a in saved]).astype(np.float32),
        "ids": ids,
        "held": ids > ids[-1] - n_held,
        "n_held": n_held,
        "outcomes_s": sum(float(a["seconds"]) for a in saved if "seconds" in a.files),
    }


def train_ensemble(
    env_id: str, seed: int, out: Path, path: Path, entry: dict[str, Any], eval_episodes: int, progress: bool
) -> dict[str, Any]:
    """:func:`train_waypoints` of an ensemble: its members side by side, one process each, then their ensemble.

    Each member is the run of one scorer that ``train_waypoints`` would make with the member's seed
    (:func:`member_seeds`) and the config without ``ensemble``, in ``out/members/seed_M``, so a rerun
    resumes each from its chunks. The ensemble's held-out picks are measured on the members' held-out scenes
    that no member fitted on (each draws its scenes independently, with replacement).
    The run's ``wall_s`` is its slowest member's plus its own step: the members run at once. A member that
    fails stops the others at once (each keeps its finished chunks) and its error is raised. A member's
    ``config.json`` records the ensemble's command, which is what reruns it.
    """
    import torch

    torch.set_num_threads(1)
    config = WaypointConfig.from_entry(entry)
    document = {"algo": "waypoint", "env_id": env_id, "seed": seed, "eval_episodes": eval_episodes, "hyperparams": entry}
    open_run_folder(out, {**document, "config_file": str(path)}, tuple(document))
    seeds = member_seeds(seed, config.ensemble)
    member_entry = {key: value for key, value in entry.items() if key != "ensemble"}
    folders = [out / MEMBERS_DIR / f"seed_{member}" for member in seeds]
    total = config.ensemble * config.n_scenes
    bar = tqdm(total=total, desc=f"waypoint outcomes of {len(seeds)} scorers on {env_id}", unit="scene", disable=not progress)
    calls = [
        (env_id, member, folder, path, member_entry, eval_episodes, False) for member, folder in zip(seeds, folders, strict=True)
    ]
    try:
        members = run_side_by_side(_train_scorer, calls, lambda: bar.update(scenes_done(out, config.n_scenes) - bar.n))
    finally:
        bar.close()
    start = time.perf_counter()
    ensemble = ScorerEnsemble([Scorer.load(folder / "model.zip")[0] for folder in folders], seeds)
    ensemble.save(out / "model.zip", _policy_settings(config))
    from agents.loading import write_agent_card

    write_agent_card(out, "waypoint", env_id, None)
    env = make_training_env(env_id, {}, None, False)
    picks = _ensemble_picks(ensemble, folders, env, config)
    learned = LearnedWaypointPolicy(env, ensemble, config.act_candidates, config.obstacle_slots, config.gains, seed)
    validation = validation_record(env, learned, eval_episodes)
    env.close()
    record = {
        "scenes": total,
        "member_seeds": seeds,
        **picks,
        "wall_s": round(max(m["final"]["wall_s"] for m in members) + time.perf_counter() - start, 1),
        **validation,
        "members": [m["final"] for m in members],
    }
    _write_json(out / "metrics.json", [record])
    return {"out": str(out), "model": str(out / "model.zip"), "final": record, "best": record, "validation_seed": VALIDATION_SEED}


def _ensemble_picks(ensemble: ScorerEnsemble, folders: Sequence[Path], env: Any, config: WaypointConfig) -> dict[str, Any]:
    """:func:`pick_quality` of the ensemble on its members' held-out scenes that no member trained on."""
    data = [_saved_outcomes(folder, env, config.obstacle_slots) for folder in folders]
    drawn = [_scene_seeds(member, config.n_scenes) for member in ensemble.seeds]
    # A member's scenes are drawn with replacement, so even its own fit may hold one of its held-out scenes.
    fitted = set().union(*(set(seeds[: len(seeds) - part["n_held"]].tolist()) for seeds, part in zip(drawn, data, strict=True)))
    totals: dict[str, float] = {}
    count = 0
    for seeds, part in zip(drawn, data, strict=True):
        # Scene i of a run is its i-th seed drawn; keep the held-out rows whose scene no member fitted on.
        unseen = np.isin(seeds, list(fitted), invert=True)
        rows = part["held"] & unseen[part["ids"]]
        n = len(np.unique(part["ids"][rows]))
        if n == 0:
            continue
        picks = pick_quality(ensemble, part["scenes"][rows], part["candidates"][rows], part["labels"][rows], part["ids"][rows])
        for key, value in picks.items():
            totals[key] = totals.get(key, 0.0) + n * value
        count += n
    if count == 0:  # only in a tiny run: every held-out scene was also drawn for a fit
        return {"heldout_scenes": 0, "heldout_pick_reaches": None, "heldout_direct_reaches": None, "heldout_any_reaches": None}
    return {"heldout_scenes": count, **{key: value / count for key, value in totals.items()}}


def _start_positions(env: Any, scenes: NDArray[np.float32]) -> NDArray[np.float64]:
    """``(m, 3)`` the end effector's position at each row's start configuration (scene columns 3 to 3 + n)."""
    chain = env.unwrapped.chain
    starts = scenes[:, 3 : 3 + chain.n_joints].astype(np.float64)
    unique, inverse = np.unique(starts, axis=0, return_inverse=True)
    positions = np.array([forward_kinematics(chain, q).ee_position for q in unique])
    return positions[inverse.reshape(-1)]
