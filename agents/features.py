"""A features extractor that standardises the Dict observation with statistics of the data it is fitted on.

The observation mixes scales: joint angles of order 1 rad, joint steps of at most
0.02 rad, clearances and offsets of centimetres. An MLP fitted by least squares
(behaviour cloning) learns slowly on such inputs. :class:`StandardizedExtractor`
flattens every key, as SB3's ``CombinedExtractor`` does, then subtracts a mean and
divides by a standard deviation that :meth:`StandardizedExtractor.set_statistics`
sets once from the training data. They are buffers, saved and loaded with the
policy, so the agent carries its own normalisation and needs nothing beside its zip
(unlike VecNormalize, whose statistics live outside the model). Until set they
are 0 and 1: the identity.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from numpy.typing import NDArray
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

#: Standard deviations below this count as constant entries and are left unscaled.
MIN_STD = 1e-6


class StandardizedExtractor(BaseFeaturesExtractor):
    """Flatten each key of a ``Dict`` observation in key order, then standardise the concatenation.

    Args:
        observation_space: The env's ``Dict`` space of ``Box`` entries.
        extra_size: Entries a subclass's :meth:`flatten` appends to the keys' own, standardised with them.
    """

    def __init__(self, observation_space: gym.spaces.Dict, extra_size: int = 0) -> None:
        keys = sorted(observation_space.spaces)
        size = sum(int(np.prod(observation_space.spaces[key].shape or ())) for key in keys) + extra_size
        super().__init__(observation_space, features_dim=size)
        self.keys = keys
        self.register_buffer("mean", torch.zeros(size))
        self.register_buffer("std", torch.ones(size))

    def flatten(self, observations: dict[str, Any]) -> Any:
        return torch.cat([torch.flatten(observations[key], start_dim=1) for key in self.keys], dim=1)

    def forward(self, observations: dict[str, Any]) -> Any:
        return (self.flatten(observations) - self.mean) / self.std

    def set_statistics(self, observations: dict[str, NDArray[np.float32]]) -> None:
        """Set the mean and standard deviation from ``observations`` (``{key: (N, ...)}``)."""
        with torch.no_grad():
            # A copy (torch.tensor): the observations may be an imitation data set's read-only views.
            flat = self.flatten({key: torch.tensor(value) for key, value in observations.items()})
            std = flat.std(dim=0)
            self.get_buffer("mean").copy_(flat.mean(dim=0))
            self.get_buffer("std").copy_(torch.where(std < MIN_STD, torch.ones_like(std), std))
