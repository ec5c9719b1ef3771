"""Which scene seeds serve what: design, training, validation and test never overlap.

A method looks better on the scenes it was designed or tuned on, so every published
figure comes from the test seeds, which nothing was designed, trained or selected on.

| seeds | use |
|---|---|
| 0 to 999 | design of the scene sampler, the lookahead and the gains |
| :data:`TRAINING_SEEDS` | training (issue 8's agents) |
| around 500,000 | trials in the issues |
| :data:`VALIDATION_SEED` to 999,999 (:data:`VALIDATION_END`) | validation: choosing the expert's gains, models and checkpoints |
| 1,000,000 to 1,999,999 | the first test block: it showed two faults, since fixed (a collision at a joint
  limit, and waypoint draws shared by every scene), so it counts as design |
| from :data:`TEST_SEED` | test: every rate the README publishes |
"""

from __future__ import annotations

from typing import Any

from controllers._validation import check_positive_int

#: Seeds from which training scenes are drawn: ``range(*TRAINING_SEEDS)``.
TRAINING_SEEDS = (1_000, 400_000)
#: First seed of the validation scenes.
VALIDATION_SEED = 900_000
#: One past the last validation seed: ``range(VALIDATION_SEED, VALIDATION_END)`` are the validation scenes.
VALIDATION_END = 1_000_000
#: First seed of the test scenes, the default of ``newtonpf eval --seed``.
TEST_SEED = 2_000_000


def check_validation_episodes(value: Any) -> int:
    """Return ``value`` as a count of validation episodes, or raise :class:`ValueError`.

    Validation episode ``i`` plays the scene of seed ``VALIDATION_SEED + i``, so a count
    past the validation seeds would validate on the seeds after them: the first test block
    (now design), then, from :data:`TEST_SEED`, the test scenes.
    """
    count = check_positive_int("eval_episodes", value)
    most = VALIDATION_END - VALIDATION_SEED
    if count > most:
        raise ValueError(f"eval_episodes must be at most {most:,}, the validation seeds, got {count:,}")
    return count


def check_validation_scenes(first_seed: int, episodes: int) -> None:
    """Raise :class:`ValueError` unless the scenes ``first_seed + i``, ``i < episodes``, are all validation scenes.

    A study that compares settings chooses among them, so it must not see the test scenes.
    """
    if episodes < 1 or not VALIDATION_SEED <= first_seed <= VALIDATION_END - episodes:
        raise ValueError(
            f"the episodes must be >= 1 and their scenes validation ones, seeds in [{VALIDATION_SEED:,}, "
            f"{VALIDATION_END:,}), got a first seed of {first_seed:,} and {episodes:,} episodes"
        )


def member_seeds(seed: int, ensemble: int) -> list[int]:
    """The training seeds of the ``ensemble`` members of ``newtonpf train --seed seed``: ``ensemble * seed + i``.

    So the members of different seeds' ensembles never share a seed, and member ``i`` of seed ``s`` is the run that
    ``--seed ensemble * s + i`` makes without the ensemble (``waypoint.yml`` and ``dagger.yml``'s ``ensemble`` key).
    """
    return [ensemble * seed + i for i in range(ensemble)]
