"""A features extractor that adds bounded, sharp functions of each link's gap to the standardised observation.

The expert's step near an obstacle is ruled by terms like :math:`1/c^2` of each
link's clearance :math:`c` (the Khatib repulsion) and by :math:`c / (r \\cdot a)`
(the velocity damper), which a ReLU network fed :math:`c` in metres can only
approximate piece by piece. :class:`ProximityExtractor` hands it such shapes ready
made, computed from the learner's own observation (the per-link clearances and the
``gap_rows`` key), so it still knows nothing the env does not show it. For each link
:math:`i`, with :math:`c_i \\ge 0` its clearance [m] and :math:`r_i` its ``gap_rows``
row [m per unit action]:

.. math::

    e_{ik} = \\exp(-c_i / \\sigma_k), \\qquad
    p_k = \\sum_i e_{ik}\\, \\frac{r_i}{\\lVert r_i \\rVert}, \\qquad
    z_i = \\frac{\\lVert r_i \\rVert}{\\lVert r_i \\rVert + c_i},

with the length scales :math:`\\sigma_k` of :data:`PROXIMITY_SCALES`. :math:`e`
is each link's nearness on each scale, :math:`p_k` the joint-space direction that
closes the near gaps, weighted by nearness (a zero row adds nothing), and
:math:`z_i \\in [0, 1]` how much of the gap one full tick can close (1 at contact).
All are bounded, so standardising them with the rest (:class:`agents.features.StandardizedExtractor`)
leaves no outlier at contact, as :math:`1/c` would.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch

from agents.features import StandardizedExtractor

#: The length scales :math:`\\sigma_k` [m]: from the safety filter's 5 mm bound to the repulsion's 0.1 m reach.
PROXIMITY_SCALES = (0.005, 0.01, 0.02, 0.05, 0.1)


class ProximityExtractor(StandardizedExtractor):
    """:class:`agents.features.StandardizedExtractor` with :math:`e`, :math:`p` and :math:`z` appended.

    The features are appended after the flattened keys, :math:`e` link-major
    (``n * len(PROXIMITY_SCALES)``), then :math:`p` scale-major (as many), then
    :math:`z` (``n``), and standardised with them.

    Args:
        observation_space: The env's ``Dict`` space with the ``gap_rows`` key (``gap_rows=True``);
            ``observation`` has ``6 n + 3`` entries for ``n`` links (:class:`gym_newtonpf.reach_env.ReachEnv`).

    Raises:
        ValueError: If ``gap_rows`` is missing or the two keys' sizes do not fit one ``n``.
    """

    def __init__(self, observation_space: gym.spaces.Dict) -> None:
        spaces = observation_space.spaces
        if "gap_rows" not in spaces or "observation" not in spaces:
            raise ValueError(
                "ProximityExtractor reads the observation and gap_rows keys (make the env with gap_rows=True); "
                f"the space has {sorted(spaces)}"
            )
        size = int(np.prod(spaces["observation"].shape or ()))
        n_links = (size - 3) // 6
        rows = int(np.prod(spaces["gap_rows"].shape or ()))
        if n_links < 1 or 6 * n_links + 3 != size or rows != n_links * n_links:
            raise ValueError(
                f"ProximityExtractor needs observation of 6 n + 3 entries and gap_rows of n^2 for one n >= 1, "
                f"got {size} and {rows}"
            )
        self.n_links = n_links
        super().__init__(observation_space, extra_size=n_links * (2 * len(PROXIMITY_SCALES) + 1))
        self.register_buffer("scales", torch.tensor(PROXIMITY_SCALES, dtype=torch.float32))

    def flatten(self, observations: dict[str, Any]) -> Any:
        n = self.n_links
        base = super().flatten(observations)
        clearance = torch.clamp(observations["observation"][:, 2 * n + 3 : 3 * n + 3], min=0.0)
        rows = observations["gap_rows"].reshape(-1, n, n)
        norms = torch.linalg.vector_norm(rows, dim=2)
        units = rows / torch.clamp(norms, min=1e-12)[:, :, None]
        nearness = torch.exp(-clearance[:, :, None] / self.get_buffer("scales"))  # (batch, link, scale)
        pushes = torch.einsum("bik,bij->bkj", nearness, units)  # (batch, scale, joint)
        reach = norms / (norms + clearance + 1e-12)
        return torch.cat([base, nearness.flatten(start_dim=1), pushes.flatten(start_dim=1), reach], dim=1)
