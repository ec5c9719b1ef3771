r"""An ensemble of imitation learners: it acts the mean of their actions; saved as one zip.

Learners fitted to the same expert from different seeds err in different places, and an error towards an obstacle
is what crashes. In every pair and triple measured here their mean action collided less than each member alone: the
mean of two proximity DAgger learners in 1.5 % of the medium test scenes where its members collided in 2.5 and 4.1 %
(README, imitation).

:class:`EnsemblePolicy` acts the members' mean deterministic action :math:`\bar a`, scaled down where they disagree,

.. math::

    a = \frac{\bar a}{1 + k\,\sigma}, \qquad
    \sigma = \Big(\frac{1}{M n}\sum_{m,j} (a_{m,j} - \bar a_j)^2\Big)^{1/2},

with :math:`M` members and :math:`n` joints, per observation; :math:`k = 0` (the default) is the plain mean.

**The file.** :func:`save_ensemble` writes one zip holding :data:`ENSEMBLE_DOCUMENT` (the members' file names, their
algorithm and seeds, and :math:`k`) and each member's own stable-baselines3 zip, unchanged. It is one file, so that
``newtonpf eval --agent PATH`` and ``pretrained:NAME`` take it like any model; the agent card beside it names the
algorithm :data:`ENSEMBLE_ALGORITHM`, and :func:`agents.loading.load_agent` loads it with :func:`load_ensemble`.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: The algorithm name an ensemble's agent card gives (``agent.json``).
ENSEMBLE_ALGORITHM = "ensemble"
#: The document inside an ensemble's zip; an SB3 zip never holds it, so it also tells the two apart.
ENSEMBLE_DOCUMENT = "ensemble.json"


class EnsemblePolicy:
    """The members' mean deterministic action, divided by :math:`1 + k\\sigma` (module docstring).

    Its ``predict`` has the signature the evaluator and SB3's ``evaluate_policy`` call; it always acts
    deterministically, and ignores ``state`` and ``episode_start`` (the learners here have no memory).

    Args:
        models: The members: anything with SB3's ``predict``, acting on the same env.
        slowdown: :math:`k \\ge 0`.

    Raises:
        ValueError: For no members, or a slowdown that is not a finite number >= 0.
    """

    def __init__(self, models: Sequence[Any], slowdown: float = 0.0) -> None:
        if not models:
            raise ValueError("an ensemble needs at least one member, got none")
        if isinstance(slowdown, bool) or not (isinstance(slowdown, int | float) and math.isfinite(slowdown) and slowdown >= 0):
            raise ValueError(f"an ensemble's slowdown must be a finite number >= 0, got {slowdown!r}")
        self.models, self.slowdown = list(models), float(slowdown)

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, None]:
        """The ensemble's action in [-1, 1]: ``(n,)`` for one observation, ``(batch, n)`` for a batch as SB3 takes them."""
        # Each member's acted action is clipped to the action range, as the env would clip it.
        actions = np.stack([np.clip(model.predict(observation, deterministic=True)[0], -1.0, 1.0) for model in self.models])
        mean = actions.mean(axis=0)
        # sigma per observation, so that one observation's disagreement never slows another of the batch.
        spread = np.sqrt(np.mean((actions - mean) ** 2, axis=(0, -1)))[..., None]
        return (mean / (1.0 + self.slowdown * spread)).astype(np.float32), None


def save_ensemble(path: Path, member_zips: Sequence[Path], algorithm: str, seeds: Sequence[int], slowdown: float = 0.0) -> None:
    """Write the ensemble of the SB3 models ``member_zips`` (all of ``algorithm``, trained with ``seeds``) to ``path``.

    Written to a temporary file first and then renamed, so that an interruption never leaves half an ensemble.

    Raises:
        ValueError: If ``algorithm`` is not one of :data:`agents.loading.ALGORITHMS`, the members and seeds differ in
            number, or a member's zip is missing.
    """
    from agents.loading import ALGORITHMS

    if algorithm not in ALGORITHMS:
        raise ValueError(f"an ensemble's members are models of one of {', '.join(ALGORITHMS)}, got {algorithm!r}")
    EnsemblePolicy([None] * len(member_zips), slowdown)  # the same refusals as at load time
    if len(seeds) != len(member_zips):
        raise ValueError(f"an ensemble needs a seed for each member, got {len(member_zips)} members and {len(seeds)} seeds")
    for member in member_zips:
        if not Path(member).is_file():
            raise ValueError(f"the ensemble's member {str(member)!r} is not a file")
    names = [f"member_{i}.zip" for i in range(len(member_zips))]
    document = {"members": names, "algorithm": algorithm, "member_seeds": [int(s) for s in seeds], "slowdown": float(slowdown)}
    partial = path.with_suffix(".partial")
    with zipfile.ZipFile(partial, "w") as archive:
        archive.writestr(ENSEMBLE_DOCUMENT, json.dumps(document, indent=2))
        for name, member in zip(names, member_zips, strict=True):
            archive.write(member, name)  # stored as it is: an SB3 zip is compressed already
    partial.replace(path)


def is_ensemble(path: Path) -> bool:
    """Whether ``path`` is an ensemble's zip (:func:`save_ensemble`)."""
    try:
        with zipfile.ZipFile(path) as archive:
            return ENSEMBLE_DOCUMENT in archive.namelist()
    except (OSError, zipfile.BadZipFile):
        return False


def ensemble_document(path: Path) -> dict[str, Any]:
    """The :data:`ENSEMBLE_DOCUMENT` of the ensemble saved at ``path``."""
    with zipfile.ZipFile(path) as archive:
        return dict(json.loads(archive.read(ENSEMBLE_DOCUMENT)))


def load_ensemble(path: Path, env: Any = None) -> EnsemblePolicy:
    """The ensemble saved at ``path``, its members loaded on the CPU (``env``: as for SB3's ``load``).

    Raises:
        ValueError: If ``path`` is not an ensemble's zip, or its document names an algorithm not of
            :data:`agents.loading.ALGORITHMS` or a member the zip does not hold.
    """
    from agents.loading import ALGORITHMS, algorithm_class

    if not is_ensemble(path):
        raise ValueError(f"{str(path)!r} is not an ensemble's zip: it holds no {ENSEMBLE_DOCUMENT}")
    document = ensemble_document(path)
    algorithm = document.get("algorithm")
    if algorithm not in ALGORITHMS:
        raise ValueError(f"{str(path)!r}: its members' algorithm must be one of {', '.join(ALGORITHMS)}, got {algorithm!r}")
    cls = algorithm_class(str(algorithm))
    with zipfile.ZipFile(path) as archive:
        missing = sorted(set(document["members"]) - set(archive.namelist()))
        if missing:
            raise ValueError(f"{str(path)!r} names members it does not hold: {missing}")
        members = [cls.load(io.BytesIO(archive.read(name)), env=env, device="cpu") for name in document["members"]]
    return EnsemblePolicy(members, document["slowdown"])
