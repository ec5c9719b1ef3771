r"""A policy whose mean action has a learned push away from each link's nearest gap: ``BarrierPolicy``.

The DAgger learner's crashes come from small, persistent errors towards obstacles (README, imitation). An MLP
that sees the damper's geometry (the observation's ``gap_rows``, :math:`r_i` per link :math:`i`: the metres its
nearest gap closes per unit of each joint's action) must still multiply its own output by those rows to steer
away from a gap, and MLPs represent such products poorly. This head gives it the product: the mean action is

.. math::

    \mu(o) = m(o) - \sum_i \operatorname{softplus}(b_i(o))\, \frac{r_i}{\max(\lVert r_i \rVert, \epsilon)}

with :math:`m` SB3's action head and :math:`b` a second linear head on the same latent, one output per link.
Each term turns the action away from closing link :math:`i`'s gap by an amount the network chooses from the
state; a link without an obstacle in range has :math:`r_i = 0` and no term. It is a policy, not a filter: nothing
bounds the closing of the acted action, which can still hit an obstacle (the safety filter,
:mod:`gym_newtonpf.safety_filter`, is what bounds it).

The observation must carry ``gap_rows`` (``ReachEnv(gap_rows=True)``). Everything else is SB3's
``MultiInputActorCriticPolicy``, so PPO trains, saves and loads it as usual (``policy: BarrierPolicy`` in
``dagger.yml``'s entry selects it for imitation).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch
from stable_baselines3.common.distributions import DiagGaussianDistribution, Distribution
from stable_baselines3.common.policies import ActorCriticPolicy, MultiInputActorCriticPolicy

#: The row norm [m per action unit] below which a row is not normalised (scaled by 1 / this instead): keeps the
#: direction continuous as a gap leaves the sensing range and its row falls to zero.
MIN_ROW_NORM = 1e-6
#: The push heads' initial bias: softplus(-5) = 0.0067 action units per link, so that the policy starts as an MLP.
INITIAL_PUSH_BIAS = -5.0


class BarrierPolicy(MultiInputActorCriticPolicy):
    """SB3's ``MultiInputActorCriticPolicy`` with a learned push away from each link's gap (module docstring).

    Args:
        observation_space: A ``Dict`` space with a ``gap_rows`` entry of shape ``(n * n,)`` for ``n`` joints.
        action_space: The ``(n,)`` joint-step box.
        lr_schedule: As SB3's.
        *args: Passed to SB3's policy.
        **kwargs: Passed to SB3's policy.

    Raises:
        ValueError: If the observation has no ``gap_rows`` of shape ``(n * n,)``, or the actions are not an ``(n,)``
            box.
    """

    def __init__(
        self,
        observation_space: gym.spaces.Dict,
        action_space: gym.spaces.Space[Any],
        lr_schedule: Any,
        *args: Any,
        **kwargs: Any,
    ) -> None:
        if not isinstance(action_space, gym.spaces.Box) or len(action_space.shape) != 1:
            raise ValueError(f"BarrierPolicy needs a 1-d Box action space, got {action_space}")
        joints = int(action_space.shape[0])
        rows = observation_space.spaces.get("gap_rows") if isinstance(observation_space, gym.spaces.Dict) else None
        if rows is None or tuple(rows.shape or ()) != (joints * joints,):
            found = None if rows is None else rows.shape
            raise ValueError(
                f"BarrierPolicy needs a gap_rows observation of shape ({joints * joints},) (make the env with "
                f"gap_rows=True), got {found}"
            )
        self.joints = joints
        super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)
        if not isinstance(self.action_dist, DiagGaussianDistribution):
            raise ValueError("BarrierPolicy supports the diagonal Gaussian only (use_sde=False)")

    def _build_mlp_extractor(self) -> None:
        # Here rather than after _build: SB3's _build makes the optimizer over the parameters as they are then.
        super()._build_mlp_extractor()
        self.push_net = torch.nn.Linear(self.mlp_extractor.latent_dim_pi, self.joints)
        torch.nn.init.zeros_(self.push_net.weight)
        torch.nn.init.constant_(self.push_net.bias, INITIAL_PUSH_BIAS)

    def push(self, latent_pi: torch.Tensor, observation: dict[str, torch.Tensor]) -> torch.Tensor:
        """``(B, n)`` the sum of the push terms, in action units (module docstring)."""
        rows = observation["gap_rows"].float().reshape(-1, self.joints, self.joints)
        norms = torch.linalg.vector_norm(rows, dim=2, keepdim=True)
        directions = rows / torch.clamp(norms, min=MIN_ROW_NORM)
        strength = torch.nn.functional.softplus(self.push_net(latent_pi))
        return torch.einsum("bi,bij->bj", strength, directions)

    def _get_action_dist_from_latent(self, latent_pi: torch.Tensor) -> Distribution:
        # SB3's three callers are overridden below; a new one would skip the push, so it must fail loudly instead.
        raise NotImplementedError("BarrierPolicy's action distribution needs the observation's gap_rows: use _distribution")

    def _distribution(self, latent_pi: torch.Tensor, observation: dict[str, torch.Tensor]) -> Distribution:
        mean = self.action_net(latent_pi) - self.push(latent_pi, observation)
        return self.action_dist.proba_distribution(mean, self.log_std)

    def _latents(self, obs: Any) -> tuple[torch.Tensor, torch.Tensor]:
        features = self.extract_features(obs)
        if self.share_features_extractor:
            return self.mlp_extractor(features)  # type: ignore[no-any-return]
        pi_features, vf_features = features
        return self.mlp_extractor.forward_actor(pi_features), self.mlp_extractor.forward_critic(vf_features)

    def forward(self, obs: Any, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        latent_pi, latent_vf = self._latents(obs)
        distribution = self._distribution(latent_pi, obs)
        actions = distribution.get_actions(deterministic=deterministic)
        log_prob = distribution.log_prob(actions)
        return actions.reshape((-1, self.joints)), self.value_net(latent_vf), log_prob

    def evaluate_actions(self, obs: Any, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        latent_pi, latent_vf = self._latents(obs)
        distribution = self._distribution(latent_pi, obs)
        return self.value_net(latent_vf), distribution.log_prob(actions), distribution.entropy()

    def get_distribution(self, obs: Any) -> Distribution:
        features = super(ActorCriticPolicy, self).extract_features(obs, self.pi_features_extractor)
        return self._distribution(self.mlp_extractor.forward_actor(features), obs)
