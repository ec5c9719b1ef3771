r"""Imitation of the Newton expert: behaviour cloning (BC) and DAgger, on an SB3 policy.

Written here, small, rather than taken from the ``imitation`` package (the usual
home of BC and DAgger for SB3): it pins gymnasium 0.29 and stable-baselines3 2.2,
and this project is on gymnasium 1.x and SB3 2.3 or later.

**The learner** is SB3 PPO's ``MultiInputPolicy`` (or, with ``policy: BarrierPolicy``,
:class:`agents.barrier_policy.BarrierPolicy`, whose mean action has a learned push away
from each link's nearest gap), fitted by least squares of its mean action to the
expert's action (both in the env's [-1, 1] units; SB3 clips the acted action to that
box). It is saved as a PPO model zip, so that :func:`agents.loading.load_agent`,
``newtonpf eval --agent`` and PPO fine-tuning take it as it is.

**BC** runs the expert for ``n_timesteps`` env steps of training scenes and fits
the learner to its (observation, action) pairs for ``epochs`` passes. **DAgger**
(Ross, Gordon and Bagnell, 2011) starts the same way on ``demo_timesteps``
steps, then, round after round of ``round_timesteps`` steps until
``n_timesteps``, lets the learner drive (deterministically), has the expert
label every state the learner visits, adds those pairs to the data set and
refits the learner (from its current weights) on all of it.

**How the expert labels a state it does not drive to.** The expert is
:class:`~gym_newtonpf.expert.ControllerPolicy` with its lookahead and
``replan=False``, running beside whichever policy acts. At the start of each
episode it plans its route from the start configuration, exactly as when it
drives: the scene and the start are all it knows. At every visited state its
label is that route's controller acting on the measured configuration: heading
for the chosen waypoint until the visited end effector comes within 0.1 m of it
(or for 150 ticks), then for the goal, bounded and damped as always. A label is
so a function of the scene, the start and the states visited so far, never of
what the learner will do next. Replanning is off because the learner leaves the
expert's predicted path at once, and a plan per label costs 5 to 20 ms.

**Which expert.** Newton's method labels by default; ``expert_method: gradient`` has gradient descent label
instead, bounded and passed through the velocity damper the same way, and ``expert_damping`` gives Newton's
method a heavier damping :math:`\lambda`. Both steps follow the state more smoothly than the default Newton
step :math:`(\lvert H \rvert + \lambda I)^{-1} g` (:math:`\lvert H \rvert`: the Hessian with its eigenvalues'
magnitudes), which turns sharply near obstacles, so a network fits them more closely, for a weaker expert; their
learners still collide (README, imitation).

**The damper as a loss** (``safety_weight`` :math:`w > 0`). The expert never
closes a gap fast: its damper keeps every first-order closing :math:`r_i^\top
\Delta q` of link :math:`i`'s nearest gap :math:`c_i` within :math:`\eta c_i`
(:func:`~controllers.damper.compute_gap_rows`). Least squares alone does not
know that an error towards an obstacle costs more than one away from it, and
a learner that fits the actions well still crashes (see the README's runs). So
each visited state also stores :math:`(c_i, r_i)`, and the fit adds
:math:`w` times the mean over links of :math:`(1 - s_i)^2`, with :math:`s_i =
\min(1, \eta c_i / (r_i^\top \Delta q_{max} \hat a))` the damper's scale for the
learner's action :math:`\hat a`: zero for any action the damper would let
through, so the expert's own labels never pay it.

That form saturates: where the learner pushes hardest into a small gap,
:math:`s_i \to 0` and the loss gives almost no gradient. ``safety_loss: hinge``
charges the excess closing itself, :math:`((r_i^\top \Delta q_{max} \hat a - \eta
\max(c_i - d_s, 0))_+ / \Delta q_{max})^2` [m/rad squared], which grows with the
push; ``safety_distance`` :math:`d_s` [m] (0 by default) lets it ask for the
safety filter's stricter bound, which the expert's labels may then pay where
they close a gap within :math:`d_s` of that bound.

**The expert taking over** (``takeover_distance`` :math:`d_t`, DAgger only). Plain DAgger's learner ends an
episode at its first collision, so the states past a collision it would have made, where a safe learner must
recover, are never visited. With :math:`d_t \ge 0` [m] the expert acts instead of the learner on every tick where
the learner's action would close some link's nearest gap (the damper loss's ``gap_rows``) faster than the
damper's rate with the bound :math:`d_t` allows, :math:`r_i^\top \Delta q_{max} \hat a > \eta \max(c_i - d_t, 0)`
(:func:`breaks_bound`), and the learner takes back the next tick; every state is labelled as before. It is a gate
in the spirit of SafeDAgger (Zhang and Cho, 2017) and HG-DAgger (Kelly et al., 2019); unlike HG-DAgger's, the
expert acts one tick at a time and every state joins the data. The test looks at each link's nearest obstacle
only, where the expert's damper bounds every link-obstacle pair. Only the collection uses it: validation and
evaluation run the learner alone.

**Ensembles** (``ensemble: M``). Learners of different seeds err in different places, and their mean action has
collided less than each of them wherever it was measured (:mod:`agents.ensemble`). With ``M`` > 1 a run trains
``M`` learners side by side, one process each, each the run its own seed would make alone, and saves them as one
agent that acts their mean (:func:`train_ensemble`).

**Model selection** uses the validation scenes after every round
(``best_model.zip``); the data come from training scenes, drawn from
:data:`~agents.seeds.TRAINING_SEEDS` by a generator seeded with the run seed.
A tenth of the first round's expert episodes is held out of the fit: the
root-mean-square action error on it (``heldout_action_rmse``) says how well the
learner fits the expert on states the expert itself visits.

**Resuming.** Each round's data are checkpointed as soon as they are collected,
and the learner and the optimiser after its fit (``state.json`` last each time);
rerunning the same command continues from there: a fit cut short starts again on
the saved data, a collection cut short starts its round again.
"""

from __future__ import annotations

import json
import operator
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray
from tqdm.auto import tqdm

from agents.ensemble import ENSEMBLE_ALGORITHM, load_ensemble, save_ensemble
from agents.loading import write_agent_card
from agents.seeds import TRAINING_SEEDS, VALIDATION_SEED, check_validation_episodes, member_seeds
from agents.side_by_side import MEMBERS_DIR, run_side_by_side
from agents.training import (
    _write_json,
    make_training_env,
    open_run_folder,
    save_model,
    validation_record,
    validation_score,
)
from agents.zoo_config import config_path, read_entry
from controllers._validation import check_positive_int
from controllers.damper import compute_gap_rows
from gym_newtonpf.expert import DAMPER_FRACTION, DEFAULT_GAINS, DEFAULT_LOOKAHEAD, ControllerPolicy, uniform_damping

IMITATION_RUNS = ("bc", "dagger")
#: The damper loss's forms (module docstring).
DAMPER_LOSS_FORMS = ("scale", "hinge")
#: Gap stored for a link without obstacles [m]: far beyond any scene, so that the damper loss ignores it.
NO_OBSTACLE_GAP = 1e3
#: Share of the first round's expert episodes held out of the fit.
HELDOUT_SHARE = 0.1
#: The controllers that may label. Not momentum: its step carries a velocity built from its own earlier steps, which
#: the learner did not take, so its label at a visited state would not be a function of what the expert knows there.
LABELLING_METHODS = ("newton", "gradient")
#: The learner's policy classes: SB3's, or :class:`agents.barrier_policy.BarrierPolicy` (a learned push away from
#: each link's nearest gap; the observation must carry ``gap_rows``).
LEARNER_POLICIES = ("MultiInputPolicy", "BarrierPolicy")


@dataclass(frozen=True)
class ImitationConfig:
    r"""An imitation run's settings (one env's entry of ``agents/configs/bc.yml`` or ``dagger.yml``).

    Attributes:
        n_timesteps: Env steps in all, expert and learner together.
        demo_timesteps: Env steps the expert drives first (BC: all of them).
        round_timesteps: Env steps the learner drives per DAgger round (0 for BC).
        epochs: Passes over the data set per fit.
        batch_size: Pairs per gradient step.
        learning_rate: Adam's step size.
        policy: The learner's policy class, one of :data:`LEARNER_POLICIES`.
        policy_kwargs: SB3 ``policy_kwargs`` of the learner's PPO policy (a zoo-style string or a dict).
        expert_lookahead: The labelling expert's waypoints (0: reactive).
        expert_gains: The labelling expert's gains (``"margin"`` or ``"paper"``).
        expert_method: The labelling expert's controller, one of :data:`LABELLING_METHODS`: ``"newton"`` (the
            default) or ``"gradient"`` (gradient descent, whose step is a smoother function of the state).
        expert_damping: Newton's damping :math:`\bar\lambda_{max} = \bar\epsilon` [m^2] (> 0; both
            :class:`~controllers.newton.DampingParams` fields), or ``None`` for its defaults (1 m^2).
        env_kwargs: ``gym.make`` keyword arguments (e.g. ``{"obstacle_slots": 16}``).
        safety_weight: :math:`w \ge 0` of the damper loss (module docstring); 0 fits the actions alone.
        safety_loss: The damper loss's form, ``"scale"`` (:math:`(1 - s_i)^2`) or ``"hinge"`` (module docstring).
        safety_distance: :math:`d_s \ge 0` [m] of the damper loss's bound.
        proximity_weight: :math:`\alpha \ge 0` of the action loss's proximity weighting: each pair's squared error
            counts :math:`1 + \alpha \min(1, \max(0, 1 - c_{min} / d_p))` times, :math:`c_{min}` the state's smallest gap;
            0 weighs every pair alike. Needs the damper loss's stored gaps (``safety_weight`` > 0).
        proximity_distance: :math:`d_p > 0` [m] of that weighting.
        max_grad_norm: Each gradient step's largest norm (> 0; ``torch.nn.utils.clip_grad_norm_``), or ``None``
            to leave the steps unclipped. The hinge loss has heavy tails: in a pass of ``dagger.yml``'s fit the
            largest gradient is 50 to 250 times the median (``studies/fit_gradients.py``), and Adam turns such a
            spike into a step of up to about :math:`3\,\alpha` in every weight at once.
        takeover_distance: :math:`d_t \ge 0` [m] of the expert's takeover in DAgger's learner rounds (module
            docstring), or ``None`` (the default) for the learner alone.
        fit_pairs: Pairs each pass of a fit draws from the data set, without replacement and afresh each pass
            (>= 1), or ``None`` (the default) for all of them. A fit's steps otherwise grow with the data set: a
            round of ``dagger.yml`` with the proximity features takes about 0.6 ms more per pair in it on the
            2-core CI machine, most of it the fit's passes (README, imitation).
        ensemble: Learners to train side by side and act as one (>= 1; :mod:`agents.ensemble`), member ``i`` of
            ``newtonpf train --seed S`` being the run of seed ``ensemble * S + i`` without this key
            (:func:`~agents.seeds.member_seeds`), in ``OUT/members/seed_M``; 1 (the default) trains one learner.
    """

    n_timesteps: int
    demo_timesteps: int
    round_timesteps: int
    epochs: int
    batch_size: int = 256
    learning_rate: float = 1e-3
    policy: str = "MultiInputPolicy"
    policy_kwargs: Any = "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-2.0)"
    expert_lookahead: int = DEFAULT_LOOKAHEAD
    expert_gains: str = DEFAULT_GAINS
    expert_method: str = "newton"
    expert_damping: float | None = None
    env_kwargs: Any = None
    safety_weight: float = 0.0
    safety_loss: str = "scale"
    safety_distance: float = 0.0
    proximity_weight: float = 0.0
    proximity_distance: float = 0.02
    max_grad_norm: float | None = None
    takeover_distance: float | None = None
    fit_pairs: int | None = None
    ensemble: int = 1

    @classmethod
    def from_entry(cls, entry: dict[str, Any], algo: str) -> ImitationConfig:
        entry = dict(entry)
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(entry) - known)
        if unknown:
            raise ValueError(f"{algo} config: unknown keys {unknown}; valid: {', '.join(sorted(known))}")
        for key in ("n_timesteps", "demo_timesteps", "round_timesteps"):
            if key in entry:
                entry[key] = int(float(entry[key]))
        # The numeric keys, their valid ranges, and whether null is valid (max_grad_norm's: unclipped).
        numeric = (
            ("safety_weight", ">= 0", False),
            ("safety_distance", ">= 0", False),
            ("proximity_weight", ">= 0", False),
            ("proximity_distance", "> 0", False),
            ("max_grad_norm", "> 0 or null", True),
            ("takeover_distance", ">= 0 or null", True),
        )
        for key, bound, nullable in numeric:
            if key in entry and not (nullable and entry[key] is None):
                if isinstance(entry[key], bool):
                    raise ValueError(f"{key} must be a number {bound}, got {entry[key]!r}")
                try:
                    entry[key] = float(entry[key])  # YAML reads 1e-2 as a string
                except (TypeError, ValueError):
                    raise ValueError(f"{key} must be a number {bound}, got {entry[key]!r}") from None
        # None keeps Newton's defaults.
        damping = uniform_damping(entry.get("expert_damping"), "expert_damping", entry.get("expert_method", "newton"))
        if damping is not None:
            entry["expert_damping"] = damping.max_damping
        if algo == "bc":
            entry.setdefault("demo_timesteps", entry.get("n_timesteps"))
            entry.setdefault("round_timesteps", 0)
        missing = sorted({"n_timesteps", "demo_timesteps", "round_timesteps", "epochs"} - set(entry))
        if missing:
            raise ValueError(f"{algo} config: missing keys {missing}")
        config = cls(**entry)
        check_positive_int("n_timesteps", config.n_timesteps)
        check_positive_int("demo_timesteps", config.demo_timesteps)
        check_positive_int("epochs", config.epochs)
        check_positive_int("batch_size", config.batch_size)
        check_positive_int("expert_lookahead", config.expert_lookahead, minimum=0)
        if config.policy not in LEARNER_POLICIES:
            raise ValueError(f"policy must be one of {', '.join(LEARNER_POLICIES)}, got {config.policy!r}")
        if config.expert_method not in LABELLING_METHODS:
            raise ValueError(f"expert_method must be one of {', '.join(LABELLING_METHODS)}, got {config.expert_method!r}")
        if not config.safety_weight >= 0.0:
            raise ValueError(f"safety_weight must be >= 0, got {config.safety_weight}")
        if not config.safety_distance >= 0.0:
            raise ValueError(f"safety_distance must be >= 0, got {config.safety_distance}")
        if not 0.0 <= config.proximity_weight < float("inf"):
            raise ValueError(f"proximity_weight must be a finite number >= 0, got {config.proximity_weight}")
        if not 0.0 < config.proximity_distance < float("inf"):
            raise ValueError(f"proximity_distance must be a finite number > 0 [m], got {config.proximity_distance}")
        if config.proximity_weight > 0.0 and config.safety_weight <= 0.0:
            raise ValueError(
                f"proximity_weight {config.proximity_weight} needs the damper loss's stored gaps: safety_weight must be "
                f"> 0, got {config.safety_weight}"
            )
        if config.policy == "BarrierPolicy" and not (config.env_kwargs or {}).get("gap_rows"):
            raise ValueError(
                "policy BarrierPolicy reads the gap_rows observation: env_kwargs must set gap_rows: true, "
                f"got {config.env_kwargs!r}"
            )
        if config.max_grad_norm is not None and not 0.0 < config.max_grad_norm < float("inf"):
            raise ValueError(f"max_grad_norm must be a finite number > 0 or null, got {config.max_grad_norm}")
        if config.takeover_distance is not None:
            if not 0.0 <= config.takeover_distance < float("inf"):
                raise ValueError(f"takeover_distance must be a finite number >= 0 [m] or null, got {config.takeover_distance}")
            if algo != "dagger":
                raise ValueError(f"takeover_distance {config.takeover_distance} gates DAgger's learner rounds; {algo} has none")
        if config.fit_pairs is not None:
            check_positive_int("fit_pairs", config.fit_pairs)
        check_positive_int("ensemble", config.ensemble)
        if config.safety_loss not in DAMPER_LOSS_FORMS:
            raise ValueError(f"safety_loss must be one of {', '.join(DAMPER_LOSS_FORMS)}, got {config.safety_loss!r}")
        if algo == "dagger":
            check_positive_int("round_timesteps", config.round_timesteps)
        if config.demo_timesteps > config.n_timesteps:
            raise ValueError(f"demo_timesteps ({config.demo_timesteps}) must not exceed n_timesteps ({config.n_timesteps})")
        return config


class Dataset:
    """Observation-action pairs, growing round by round, with optional per-state extras; saved as one ``.npz``.

    Each quantity is one contiguous array, with room for the states to come (:meth:`reserve`; else grown by half
    again when full, amortised O(1) per added state), so that a fit reads views of it rather than stacking
    copies: a round of a ``dagger.yml`` run near 1M steps peaked at 3.9 GB this way, at 7.9 GB with per-state
    arrays stacked for each fit (README, "Training agents"). Columns are named as in the saved file: ``actions``
    ``(N, n)``, ``episode_ids`` ``(N,)``, ``obs_KEY`` per observation key and ``extra_KEY`` per extra (the damper
    loss's ``gaps`` and ``rows``), all float32 but the episode ids.
    """

    #: The capacity of the first allocation [states].
    INITIAL_CAPACITY = 1024

    def __init__(self) -> None:
        self._columns: dict[str, NDArray[Any]] = {}
        self._size = 0
        self._capacity = self.INITIAL_CAPACITY

    def __len__(self) -> int:
        return self._size

    @property
    def actions(self) -> NDArray[np.float32]:
        """``(N, n)`` the labels (a read-only view)."""
        return self._column("actions")

    @property
    def episode_ids(self) -> NDArray[np.int64]:
        """``(N,)`` the episode each pair comes from (a read-only view)."""
        return self._column("episode_ids")

    def _column(self, name: str) -> NDArray[Any]:
        """The column's filled rows, as a read-only view: the data set is only ever appended to."""
        column = self._columns.get(name)
        view = np.zeros(0, np.int64 if name == "episode_ids" else np.float32) if column is None else column[: self._size]
        view.flags.writeable = False
        return view

    def add(
        self,
        observation: dict[str, NDArray[np.float32]],
        action: NDArray[np.float32],
        episode: int,
        extras: dict[str, NDArray[np.float64]] | None = None,
    ) -> None:
        """Append one state.

        Raises:
            ValueError: If its observation keys or extras, or the shape of any of them, differ from the states'
                before it.
            TypeError: If ``episode`` is not an integer.
        """
        row: dict[str, Any] = {"actions": action, "episode_ids": operator.index(episode)}
        row.update({f"obs_{key}": value for key, value in observation.items()})
        row.update({f"extra_{key}": value for key, value in (extras or {}).items()})
        if not self._columns:
            for name, value in row.items():
                dtype = np.int64 if name == "episode_ids" else np.float32
                self._columns[name] = np.empty((self._capacity, *np.shape(value)), dtype)
        elif row.keys() != self._columns.keys():
            raise ValueError(f"a state with columns {sorted(row)} cannot join a data set of {sorted(self._columns)}")
        for name, value in row.items():
            if np.shape(value) != self._columns[name].shape[1:]:
                raise ValueError(f"{name} has shape {np.shape(value)}, the data set's {self._columns[name].shape[1:]}")
        if self._size == self._capacity:
            self.reserve(max(self.INITIAL_CAPACITY, self._capacity + self._capacity // 2))
        for name, value in row.items():
            self._columns[name][self._size] = value
        self._size += 1

    def reserve(self, capacity: int) -> None:
        """Make room for ``capacity`` states in all, so that none of them moves the data.

        Untouched room costs address space, not memory, where growing as states arrive would briefly hold the
        data twice over (old and new arrays); a run that knows its budget reserves it once, so that one too large
        for the machine fails at its start (``MemoryError``) rather than hours into it.
        """
        check_positive_int("capacity", capacity)
        if capacity <= self._capacity:
            return
        self._capacity = capacity
        for name, column in self._columns.items():
            larger = np.empty((capacity, *column.shape[1:]), column.dtype)
            larger[: self._size] = column[: self._size]
            self._columns[name] = larger

    def _select(self, names: list[str], mask: NDArray[np.bool_] | None) -> list[NDArray[Any]]:
        """The columns ``names``, where ``mask``: views where it picks one run of pairs, copies elsewhere."""
        if mask is None:
            return [self._column(name) for name in names]
        mask = np.asarray(mask)
        if mask.dtype != np.bool_ or mask.shape != (self._size,):
            raise ValueError(f"mask must be a boolean array of shape ({self._size},), got {mask.dtype} {mask.shape}")
        picked = np.flatnonzero(mask)
        if len(picked) == 0 or picked[-1] - picked[0] + 1 == len(picked):
            # The held-out pairs are the first episodes' and the training pairs the rest: each is one slice.
            span = slice(int(picked[0]), int(picked[-1]) + 1) if len(picked) else slice(0, 0)
            return [self._column(name)[span] for name in names]
        return [self._column(name)[picked] for name in names]

    def extra_arrays(self, mask: NDArray[np.bool_] | None = None) -> dict[str, NDArray[np.float32]]:
        """``{key: (N, ...)}`` of the extras, optionally only where ``mask`` (read-only views where it can)."""
        names = [name for name in self._columns if name.startswith("extra_")]
        return {name[6:]: value for name, value in zip(names, self._select(names, mask), strict=True)}

    def arrays(self, mask: NDArray[np.bool_] | None = None) -> tuple[dict[str, NDArray[np.float32]], NDArray[np.float32]]:
        """``({key: (N, ...)}, (N, n))``, optionally only where ``mask`` (read-only views where it can)."""
        names = [name for name in self._columns if name.startswith("obs_")]
        *observations, actions = self._select([*names, "actions"], mask)
        return {name[4:]: value for name, value in zip(names, observations, strict=True)}, actions

    def save(self, path: Path) -> None:
        partial = path.with_name(path.name + ".partial.npz")
        columns: dict[str, Any] = {name: self._column(name) for name in self._columns}
        # Uncompressed: the states hardly compress (1.2 GB against 2.3 at 1M pairs), and every round saves them, in
        # 61 s compressed against 7 s at that size on the 2-core CI machine (README, imitation).
        np.savez(partial, **columns)
        partial.replace(path)

    @classmethod
    def load(cls, path: Path, size: int) -> Dataset:
        """The first ``size`` pairs saved at ``path``.

        Raises:
            ValueError: If a column of the file holds fewer than ``size`` pairs.
        """
        dataset = cls()
        with np.load(path) as archive:
            for name in archive.files:
                column = archive[name]
                if len(column) < size:
                    raise ValueError(f"{path} holds {len(column)} pairs of {name}, fewer than the {size} asked for")
                # A copy of the first pairs only, so that the rest of a longer file is not kept alive.
                dataset._columns[name] = column[:size].copy() if len(column) > size else column
        dataset._size = size if dataset._columns else 0
        dataset._capacity = dataset._size
        return dataset


def collect(
    env: gym.Env[Any, Any],
    labeller: ControllerPolicy,
    learner: Any,
    seeds: Any,
    budget: int,
    dataset: Dataset,
    first_episode: int,
    progress: Any = None,
    gap_rows: bool = False,
    takeover: float | None = None,
) -> tuple[int, int, int]:
    """Episodes from ``seeds`` until ``budget`` env steps: ``learner`` acts (the expert if ``None``), the expert labels.

    With ``gap_rows``, every state also stores its ``gaps`` and ``rows``
    (:func:`~controllers.damper.compute_gap_rows` at the observed configuration), for the damper loss. With a
    ``takeover`` distance :math:`d_t` [m], the expert acts wherever :func:`breaks_bound` finds that the learner's
    action would close a link's nearest gap too fast for the bound :math:`d_t` (module docstring).

    Returns:
        The env steps taken, the episodes run (the last episode finishes even past the budget), and the steps the
        expert took over from the learner.
    """
    base: Any = env.unwrapped
    # The expert's own rounds have no learner to take over from.
    gate = takeover if learner is not None else None
    steps = episodes = taken = 0
    while steps < budget:
        observation, _ = env.reset(seed=int(next(seeds)))
        while True:
            label, _ = labeller.predict(observation)
            action = label if learner is None else learner.predict(observation, deterministic=True)[0]
            extras = None
            if gap_rows or gate is not None:
                gaps, rows = compute_gap_rows(base.field, base.joint_angles)
                extras = {"gaps": np.minimum(gaps, NO_OBSTACLE_GAP), "rows": rows} if gap_rows else None
                if gate is not None and breaks_bound(action, gaps, rows, base.max_joint_step, gate):
                    action = label
                    taken += 1
            dataset.add(observation, label, first_episode + episodes, extras)
            observation, _, terminated, truncated, _ = env.step(np.asarray(action, dtype=np.float32))
            steps += 1
            if progress is not None:
                progress.update(1)
            if terminated or truncated:
                break
        episodes += 1
    return steps, episodes, taken


def breaks_bound(
    action: NDArray[np.float32], gaps: NDArray[np.float64], rows: NDArray[np.float64], max_joint_step: float, distance: float
) -> bool:
    r"""Whether ``action`` closes some link's nearest gap faster than the damper's rate allows with the bound ``distance``.

    That is :math:`r_i^\top \Delta q_{max} \hat a > \eta \max(c_i - d, 0)` for some link :math:`i`, with
    :math:`\hat a` the action clipped to [-1, 1] as SB3 acts it and :math:`\eta` =
    :data:`~gym_newtonpf.expert.DAMPER_FRACTION`. Only each link's nearest obstacle is tested, as the damper loss
    does; the damper itself bounds every link-obstacle pair.

    Args:
        action: ``(n,)`` the action, in the env's [-1, 1] units.
        gaps: ``(n,)`` each link's nearest gap :math:`c_i` [m] (``inf`` without obstacles), from
            :func:`~controllers.damper.compute_gap_rows`.
        rows: ``(n, n)`` each link's gap row :math:`r_i` [m/rad], from the same call.
        max_joint_step: The env's action unit :math:`\Delta q_{max}` [rad].
        distance: The bound :math:`d \ge 0` [m] short of contact.

    Returns:
        ``True`` where some link's first-order closing exceeds its allowance.
    """
    closing = rows @ (np.clip(np.asarray(action, np.float64), -1.0, 1.0) * max_joint_step)
    return bool(np.any(closing > DAMPER_FRACTION * np.maximum(gaps - distance, 0.0)))


def _training_seeds(seed: int) -> Any:
    rng = np.random.default_rng([seed, 8])
    while True:
        yield int(rng.integers(*TRAINING_SEEDS))


def _policy_mean(policy: Any, observations: dict[str, Any]) -> Any:
    return policy.get_distribution(observations).distribution.mean


def _shared_tensor(array: NDArray[Any]) -> Any:
    """A tensor on ``array``'s memory, a read-only view of the data set included, without copying it.

    Torch warns that it cannot honour a read-only flag; the fit only reads these (it gathers each batch into a
    new tensor), so the warning is silenced here and nowhere else.
    """
    import torch

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="The given NumPy array is not writable", category=UserWarning)
        return torch.as_tensor(array)


def fit(
    model: Any,
    optimizer: Any,
    observations: dict[str, NDArray[np.float32]],
    actions: NDArray[np.float32],
    epochs: int,
    batch_size: int,
    seed: int,
    damper: DamperLoss | None = None,
    max_grad_norm: float | None = None,
    grad_norms: list[float] | None = None,
    weights: NDArray[np.float32] | None = None,
    pairs_per_epoch: int | None = None,
) -> float:
    """``epochs`` passes of least squares of the policy's mean action on ``actions``, plus ``damper``'s loss if given.

    Each pass visits ``pairs_per_epoch`` pairs drawn without replacement, afresh each pass (``None``, or a count of
    the data set's size or more: every pair; :attr:`ImitationConfig.fit_pairs`).

    ``weights`` ``(N,)`` weighs each pair's squared error (a weighted mean over the batch; ``None``: all alike,
    :func:`proximity_weights`).

    Each step's gradient is scaled down to norm ``max_grad_norm`` where it is longer (``None``: never). A list given
    as ``grad_norms`` gets each step's gradient norm before that (``studies/fit_gradients.py``).

    Returns:
        The last epoch's mean loss.
    """
    import torch

    if pairs_per_epoch is not None:
        check_positive_int("pairs_per_epoch", pairs_per_epoch)
    policy = model.policy
    policy.set_training_mode(True)
    generator = np.random.default_rng(seed)
    target_all = _shared_tensor(actions)
    tensors = {key: _shared_tensor(value) for key, value in observations.items()}
    if damper is not None:
        gaps_all, rows_all = _shared_tensor(damper.gaps), _shared_tensor(damper.rows)
    if weights is not None and len(weights) != len(actions):
        raise ValueError(f"weights must give one weight per pair: {len(weights)} weights for {len(actions)} pairs")
    weights_all = None if weights is None else torch.as_tensor(weights)
    loss_sum, batches = 0.0, 0
    for _ in range(epochs):
        # The whole permutation is drawn either way, so that a cap changes which pairs a pass sees, not the draws.
        order = torch.as_tensor(generator.permutation(len(actions))[:pairs_per_epoch])
        loss_sum, batches = 0.0, 0
        for start in range(0, len(order), batch_size):
            index = order[start : start + batch_size]
            mean = _policy_mean(policy, {key: value[index] for key, value in tensors.items()})
            if weights_all is None:
                loss = torch.nn.functional.mse_loss(mean, target_all[index])
            else:
                weight = weights_all[index]
                loss = (weight * ((mean - target_all[index]) ** 2).mean(dim=1)).sum() / weight.sum()
            if damper is not None:
                loss = loss + damper.weight * damper.penalty(mean, gaps_all[index], rows_all[index])
            optimizer.zero_grad()
            loss.backward()
            if max_grad_norm is not None or grad_norms is not None:
                # An infinite bound leaves the gradient as it is and still returns its norm.
                bound = max_grad_norm if max_grad_norm is not None else float("inf")
                norm = torch.nn.utils.clip_grad_norm_(policy.parameters(), bound)
                if grad_norms is not None:
                    grad_norms.append(float(norm))
            optimizer.step()
            loss_sum, batches = loss_sum + loss.item(), batches + 1
    policy.set_training_mode(False)
    return loss_sum / max(batches, 1)


@dataclass(frozen=True)
class DamperLoss:
    r"""The damper loss of the module docstring over a data set.

    Attributes:
        gaps: ``(N, n)`` every link's nearest gap [m].
        rows: ``(N, n, n)`` their first-order closing per joint [m/rad].
        weight: :math:`w`.
        fraction: The damper's :math:`\eta`.
        max_joint_step: The env's action unit [rad].
        form: ``"scale"`` or ``"hinge"``.
        security: :math:`d_s` [m].
    """

    gaps: NDArray[np.float32]
    rows: NDArray[np.float32]
    weight: float
    fraction: float
    max_joint_step: float
    form: str = "scale"
    security: float = 0.0

    def excess(self, mean: Any, gaps: Any, rows: Any) -> Any:
        """``(B, n)`` each link's term of the loss's ``form`` before squaring, for the ``(B, n)`` actions ``mean`` (torch).

        The hinge's is the closing beyond the bound in action units, the scale form's :math:`1 - s_i`; 0 within it.
        """
        import torch

        action = torch.clamp(mean, -1.0, 1.0)  # SB3 clips the acted action to the box
        closing = torch.einsum("bij,bj->bi", rows, action) * self.max_joint_step
        allowed = self.fraction * torch.clamp(gaps - self.security, min=0.0)
        if self.form == "hinge":
            return torch.relu(closing - allowed) / self.max_joint_step
        # 1 - s = 1 - allowed / closing where the step closes faster than allowed, else 0.
        return torch.relu(closing - allowed) / torch.clamp(closing, min=1e-12)

    def penalty(self, mean: Any, gaps: Any, rows: Any) -> Any:
        """Mean over the batch and the links of the squared :meth:`excess` (torch)."""
        excess = self.excess(mean, gaps, rows)
        return (excess * excess).mean()


def proximity_weights(gaps: NDArray[np.float32], weight: float, distance: float) -> NDArray[np.float32] | None:
    r"""``(N,)`` each pair's weight :math:`1 + \alpha \min(1, \max(0, 1 - c_{min} / d_p))` from its ``(N, n)`` link ``gaps`` [m].

    ``None`` where ``weight`` (:math:`\alpha`) is 0. ``distance`` is :math:`d_p` [m] (:class:`ImitationConfig`).
    """
    if weight <= 0.0:
        return None
    nearest = gaps.min(axis=1)
    # Clipped at 1 too: a gap below 0 (a link inside an obstacle) weighs as much as contact, not more.
    return (1.0 + weight * np.clip(1.0 - nearest / distance, 0.0, 1.0)).astype(np.float32)


def heldout_mask(dataset: Dataset, demo_episodes: int) -> NDArray[np.bool_]:
    """``(N,)`` which pairs are held out: those of the first :data:`HELDOUT_SHARE` of the expert's ``demo_episodes``."""
    return dataset.episode_ids < max(1, round(HELDOUT_SHARE * demo_episodes))


def make_damper_loss(
    config: ImitationConfig, dataset: Dataset, mask: NDArray[np.bool_], max_joint_step: float
) -> DamperLoss | None:
    """The fit's damper loss over ``dataset``'s pairs ``mask`` (``None`` where ``config.safety_weight`` is 0).

    ``max_joint_step`` is the env's action unit [rad].
    """
    if config.safety_weight <= 0.0:
        return None
    extras = dataset.extra_arrays(mask)
    return DamperLoss(
        extras["gaps"],
        extras["rows"],
        config.safety_weight,
        DAMPER_FRACTION,
        max_joint_step,
        config.safety_loss,
        config.safety_distance,
    )


def set_input_statistics(model: Any, observations: dict[str, NDArray[np.float32]]) -> None:
    """Fix the policy's input standardisation from the first round's data, if it has one (:mod:`agents.features`)."""
    from agents.features import StandardizedExtractor

    policy = model.policy
    for extractor in {
        id(e): e for e in (policy.features_extractor, policy.pi_features_extractor, policy.vf_features_extractor)
    }.values():
        if isinstance(extractor, StandardizedExtractor):
            extractor.set_statistics(observations)


def action_rmse(model: Any, observations: dict[str, NDArray[np.float32]], actions: NDArray[np.float32]) -> float:
    """Root-mean-square difference between the learner's acted (clipped) action and ``actions``."""
    predicted, _ = model.predict(observations, deterministic=True)
    return float(np.sqrt(np.mean((np.clip(predicted, -1.0, 1.0) - actions) ** 2)))


def on_policy_rmse(model: Any, env: gym.Env[Any, Any], labeller: ControllerPolicy, seeds: Any) -> float:
    """The learner's root-mean-square action error against the expert's labels on the states it drives to.

    The quantity DAgger minimises and behaviour cloning does not see: one episode
    per seed in ``seeds``, the learner acting (deterministic), ``labeller`` labelling.
    """
    errors = []
    for seed in seeds:
        observation, _ = env.reset(seed=int(seed))
        while True:
            label, _ = labeller.predict(observation)
            action, _ = model.predict(observation, deterministic=True)
            action = np.clip(action, -1.0, 1.0)
            errors.append(np.mean((action - label) ** 2))
            observation, _, terminated, truncated, _ = env.step(action.astype(np.float32))
            if terminated or truncated:
                break
    return float(np.sqrt(np.mean(errors)))


@dataclass(frozen=True)
class ImitationSpec:
    """What ``newtonpf train --algo bc|dagger`` was asked for (fields as :class:`agents.training.RunSpec`)."""

    algo: str
    env_id: str
    seed: int
    out: Path
    steps: int | None = None
    config: Path | None = None
    eval_episodes: int = 50
    torch_threads: int = 1

    def __post_init__(self) -> None:
        check_positive_int("torch_threads", self.torch_threads)
        if self.algo not in IMITATION_RUNS:
            raise ValueError(f"algo must be one of {IMITATION_RUNS}, got {self.algo!r}")
        check_positive_int("seed", self.seed, minimum=0)
        if self.steps is not None:
            check_positive_int("steps", self.steps)
        check_validation_episodes(self.eval_episodes)


def _new_model(env: gym.Env[Any, Any], config: ImitationConfig, seed: int) -> Any:
    from stable_baselines3 import PPO

    from agents.zoo_config import _evaluate

    kwargs = _evaluate("policy_kwargs", config.policy_kwargs) if isinstance(config.policy_kwargs, str) else config.policy_kwargs
    policy: Any = config.policy
    if policy == "BarrierPolicy":
        from agents.barrier_policy import BarrierPolicy

        policy = BarrierPolicy
    return PPO(policy, env, policy_kwargs=kwargs, seed=seed, device="cpu", verbose=0)


def _pairs_to_come(steps_left: int, env: gym.Env[Any, Any]) -> int:
    """An upper bound on the pairs (one per env step) a run with ``steps_left`` env steps still collects.

    A round's last episode finishes past its budget, by less than one episode, and the next round's budget is
    what is left of the run's: so the run ends less than one episode past its own.
    """
    if steps_left <= 0:
        return 0
    episode_steps = env.spec.max_episode_steps if env.spec is not None and env.spec.max_episode_steps else 0
    return steps_left + episode_steps


def _fit_round(
    model: Any,
    optimizer: Any,
    dataset: Dataset,
    state: dict[str, Any],
    config: ImitationConfig,
    spec: ImitationSpec,
    env: gym.Env[Any, Any],
    eval_env: gym.Env[Any, Any],
) -> dict[str, Any]:
    """Refit the learner on the data set's training pairs; the round's record, validation included.

    A function of its own so that its views of the data set die with it: one kept across the next round's
    collection would hold the data set's old arrays alive when they grow.
    """
    heldout = heldout_mask(dataset, state["demo_episodes"])
    train_obs, train_actions = dataset.arrays(~heldout)
    if state["rounds"] == 0:
        set_input_statistics(model, train_obs)
    base: Any = env.unwrapped
    damper = make_damper_loss(config, dataset, ~heldout, base.max_joint_step)
    loss = fit(
        model,
        optimizer,
        train_obs,
        train_actions,
        config.epochs,
        config.batch_size,
        spec.seed + state["rounds"],
        damper,
        config.max_grad_norm,
        weights=None if damper is None else proximity_weights(damper.gaps, config.proximity_weight, config.proximity_distance),
        pairs_per_epoch=config.fit_pairs,
    )
    held_obs, held_actions = dataset.arrays(heldout)
    return {
        "round": state["rounds"],
        "timesteps": state["steps"],
        "pairs": int((~heldout).sum()),
        # The expert's ticks in the round just collected (takeover_distance); 0 for the learner alone.
        "taken_over_steps": state.get("taken_over", 0),
        "train_loss": loss,
        "heldout_action_rmse": action_rmse(model, held_obs, held_actions),
        **validation_record(eval_env, model, spec.eval_episodes),
    }


def _run_document(spec: ImitationSpec, path: Path, entry: dict[str, Any], budget: int) -> dict[str, Any]:
    """The run's ``config.json`` document (:func:`agents.training.open_run_folder` adds the command and versions)."""
    return {
        "algo": spec.algo,
        "env_id": spec.env_id,
        "seed": spec.seed,
        "steps": budget,
        "eval_episodes": spec.eval_episodes,
        "validation_seed": VALIDATION_SEED,
        "config_file": str(path),
        "hyperparams": entry,
    }


#: The keys of a run's document that a rerun in the same folder must match. BC collects its demonstrations once, so
#: a larger budget would add nothing to a finished BC run; a DAgger run extends (open_run_folder).
COMPARED_KEYS = ("algo", "env_id", "seed", "steps", "eval_episodes", "hyperparams")


def _budget_spent(state: dict[str, Any], budget: int, algo: str) -> bool:
    """Whether a run with checkpoint ``state`` has no round left to collect: its budget is spent, or it is BC's."""
    return bool(state["steps"] >= budget or (algo == "bc" and state["rounds"] > 0))


def train_imitation(spec: ImitationSpec, progress: bool = True) -> dict[str, Any]:
    """Run (or resume) BC or DAgger to its budget; the final and best validation records.

    With ``ensemble`` > 1 in the config, the run trains its members side by side and saves their ensemble
    (:func:`train_ensemble`).

    Raises:
        ValueError: For a bad config, or an ``OUT`` that holds a different run.
    """
    path = spec.config if spec.config is not None else config_path(spec.algo)
    entry = read_entry(path, spec.env_id)
    config = ImitationConfig.from_entry(entry, spec.algo)
    if config.ensemble > 1:
        return train_ensemble(spec, path, entry, config, progress)
    return train_learner(spec, path, entry, progress)


def train_learner(spec: ImitationSpec, path: Path, entry: dict[str, Any], progress: bool = True) -> dict[str, Any]:
    """:func:`train_imitation` of one learner, on ``entry`` (read from the config file ``path``)."""
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(spec.torch_threads)  # agents.training's module docstring says why
    config = ImitationConfig.from_entry(entry, spec.algo)
    budget = spec.steps if spec.steps is not None else config.n_timesteps
    document = _run_document(spec, path, entry, budget)
    out = spec.out
    open_run_folder(out, document, COMPARED_KEYS, extendable=spec.algo == "dagger")
    checkpoint = out / "checkpoint"
    state_path = checkpoint / "state.json"

    env_kwargs = dict(config.env_kwargs or {})
    write_agent_card(out, "ppo", spec.env_id, None, env_kwargs)
    env = make_training_env(spec.env_id, env_kwargs, None, False)
    eval_env = make_training_env(spec.env_id, env_kwargs, None, False)
    labeller = ControllerPolicy(
        env,
        config.expert_method,
        lookahead=config.expert_lookahead,
        gains=config.expert_gains,
        replan=False,
        damping=uniform_damping(config.expert_damping),
    )
    seeds = _training_seeds(spec.seed)
    torch.manual_seed(spec.seed)
    if state_path.is_file():
        state = json.loads(state_path.read_text())
        # Before the first fit there is no learner to load yet, only the expert's data.
        fitted = state["rounds"] > 0
        model = PPO.load(checkpoint / "model.zip", env=env, device="cpu") if fitted else _new_model(env, config, spec.seed)
        # A finished run (a rerun of its command, or a finished ensemble member's) needs its learner, not its data.
        finished = not state.get("collected", False) and _budget_spent(state, budget, spec.algo)
        dataset = Dataset() if finished else Dataset.load(checkpoint / "dataset.npz", state["pairs"])
        metrics = json.loads((out / "metrics.json").read_text())[: state["rounds"]] if fitted else []
        for _ in range(state["seeds_drawn"]):
            next(seeds)
    else:
        state = {
            "rounds": 0,
            "collected": False,
            "pairs": 0,
            "steps": 0,
            "episodes": 0,
            "seeds_drawn": 0,
            "demo_episodes": 0,
            "wall_s": 0.0,
        }
        model, dataset, metrics = _new_model(env, config, spec.seed), Dataset(), []
    dataset.reserve(max(1, len(dataset) + _pairs_to_come(budget - state["steps"], env)))
    optimizer = torch.optim.Adam(model.policy.parameters(), lr=config.learning_rate)
    optimizer_path = checkpoint / "optimizer.pt"
    if state["rounds"] and optimizer_path.is_file():
        optimizer.load_state_dict(torch.load(optimizer_path))
    clock = time.perf_counter() - state["wall_s"]
    bar = tqdm(total=budget, initial=state["steps"], desc=f"{spec.algo} on {spec.env_id}", unit="step", disable=not progress)
    try:
        while True:
            first = state["rounds"] == 0
            if not state.get("collected", False):
                if _budget_spent(state, budget, spec.algo):
                    break
                # BC's one round is the whole budget (--steps included); DAgger's first is its demonstrations.
                demo = config.demo_timesteps if spec.algo == "dagger" else budget
                round_budget = min(demo if first else config.round_timesteps, budget - state["steps"])
                learner = None if first else model
                steps, episodes, taken = collect(
                    env,
                    labeller,
                    learner,
                    seeds,
                    round_budget,
                    dataset,
                    state["episodes"],
                    bar,
                    config.safety_weight > 0.0,
                    config.takeover_distance,
                )
                state["taken_over"] = taken
                state["steps"] += steps
                state["episodes"] += episodes
                state["seeds_drawn"] += episodes
                if first:
                    state["demo_episodes"] = episodes
                # The round's data are saved before the fit, so that an interruption during the fit keeps them.
                state["collected"] = True
                checkpoint.mkdir(exist_ok=True)
                dataset.save(checkpoint / "dataset.npz")
                state["pairs"], state["wall_s"] = len(dataset), time.perf_counter() - clock
                _write_json(state_path, state)
            record = _fit_round(model, optimizer, dataset, state, config, spec, env, eval_env)
            record["wall_s"] = round(time.perf_counter() - clock, 1)
            metrics.append(record)
            if progress:
                bar.write(
                    f"round {record['round']}: {record['timesteps']} steps, {record['pairs']} pairs, "
                    f"held-out rmse {record['heldout_action_rmse']:.3f}, validation success {record['success_rate']:.2f}, "
                    f"collisions {record['collision_rate']:.2f}"
                )
            best = max(metrics[:-1], key=validation_score) if len(metrics) > 1 else None
            if best is None or validation_score(record) > validation_score(best):
                save_model(model, out / "best_model.zip")
            save_model(model, checkpoint / "model.zip")
            torch.save(optimizer.state_dict(), optimizer_path.with_suffix(".partial"))
            optimizer_path.with_suffix(".partial").replace(optimizer_path)
            _write_json(out / "metrics.json", metrics)
            state["rounds"] += 1
            state["collected"] = False
            state["wall_s"] = time.perf_counter() - clock
            _write_json(state_path, state)  # last: a state.json always describes a whole checkpoint
        save_model(model, out / "model.zip")
    finally:
        bar.close()
        env.close()
        eval_env.close()
    return {
        "out": str(out),
        "model": str(out / "model.zip"),
        "best_model": str(out / "best_model.zip"),
        "final": metrics[-1] if metrics else None,
        "best": max(metrics, key=validation_score) if metrics else None,
    }


def _steps_collected(folder: Path) -> int:
    """The env steps a learner's run in ``folder`` has checkpointed (0 before its first)."""
    state = folder / "checkpoint" / "state.json"
    try:
        return int(json.loads(state.read_text())["steps"])
    except (OSError, ValueError, KeyError):
        return 0  # not written yet (it is replaced whole, never written in place): the next poll reads it


def train_ensemble(
    spec: ImitationSpec, path: Path, entry: dict[str, Any], config: ImitationConfig, progress: bool = True
) -> dict[str, Any]:
    """:func:`train_imitation` of an ensemble: its members side by side, one process each, then their ensemble.

    Each member is the run :func:`train_learner` makes with the member's seed (:func:`~agents.seeds.member_seeds`)
    and the entry without ``ensemble``, in ``OUT/members/seed_M``: so a rerun resumes each from its checkpoint, and
    a member is the run of ``newtonpf train --seed M`` with that entry (the same weights: ``tests/test_ensemble.py``).
    A member's ``config.json`` records the ensemble's command (its process inherits it), which is what reruns it.
    ``OUT/model.zip`` is the ensemble of the members' last models and ``OUT/best_model.zip`` of their best
    validation models (:func:`agents.ensemble.save_ensemble`). ``metrics.json`` holds the validation of each, in
    that order (``"model"`` names the zip), with the members' records of the models it holds (their last and their
    best); its ``wall_s`` is the slowest member's plus the ensemble's own step, since the members run at once.
    """
    budget = spec.steps if spec.steps is not None else config.n_timesteps
    out = spec.out
    open_run_folder(out, _run_document(spec, path, entry, budget), COMPARED_KEYS, extendable=spec.algo == "dagger")
    seeds = member_seeds(spec.seed, config.ensemble)
    member_entry = {key: value for key, value in entry.items() if key != "ensemble"}
    folders = [out / MEMBERS_DIR / f"seed_{member}" for member in seeds]
    calls = [
        (replace(spec, seed=member, out=folder), path, member_entry, False) for member, folder in zip(seeds, folders, strict=True)
    ]
    desc = f"{spec.algo} ensemble of {len(seeds)} on {spec.env_id}"
    bar = tqdm(total=budget * len(seeds), desc=desc, unit="step", disable=not progress)

    def poll() -> None:
        bar.update(sum(_steps_collected(folder) for folder in folders) - bar.n)

    try:
        members = run_side_by_side(train_learner, calls, poll)
    finally:
        bar.close()
    start = time.perf_counter()
    zips = ("model.zip", "best_model.zip")
    for name in zips:
        save_ensemble(out / name, [folder / name for folder in folders], "ppo", seeds)
    env_kwargs = dict(config.env_kwargs or {})
    write_agent_card(out, ENSEMBLE_ALGORITHM, spec.env_id, None, env_kwargs)
    import torch

    torch.set_num_threads(spec.torch_threads)
    eval_env = make_training_env(spec.env_id, env_kwargs, None, False)
    try:
        validations = [validation_record(eval_env, load_ensemble(out / name, eval_env), spec.eval_episodes) for name in zips]
    finally:
        eval_env.close()
    walls = [float(json.loads((folder / "checkpoint" / "state.json").read_text())["wall_s"]) for folder in folders]
    wall = round(max(walls) + time.perf_counter() - start, 1)
    final, best = (
        {"model": name, "member_seeds": seeds, **validation, "wall_s": wall, "members": [member[key] for member in members]}
        for name, validation, key in zip(zips, validations, ("final", "best"), strict=True)
    )
    _write_json(out / "metrics.json", [final, best])
    paths = {"model": str(out / "model.zip"), "best_model": str(out / "best_model.zip")}
    return {"out": str(out), **paths, "final": final, "best": best}
