"""The MAPPO actor-critic: a decentralised actor on the AGV's local observation and a critic
that also reads the global state and the agent id.

Observations come from :func:`sb3_agv.mappo.make_vec_env` laid out as
``[local (local_obs_dim) | global state | one-hot agent id]``. The actor's first layer takes
exactly ``local_obs_dim`` inputs, so what it computes cannot depend on the rest; the critic
reads all of it (``critic="central"``, MAPPO) or the local part only (``critic="local"``,
independent PPO).
"""

from __future__ import annotations

from typing import Any, Literal, Optional, Union

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import create_mlp
from torch import nn

CRITICS = ("central", "local")
#: EPyMARL's MAPPO networks for small grid worlds: two hidden layers of 64 ReLU units.
DEFAULT_NET_ARCH = {"pi": [64, 64], "vf": [64, 64]}


class LocalActorCentralCritic(nn.Module):
    """Actor and critic MLPs that read different prefixes of the observation.

    Stands in for SB3's ``MlpExtractor`` (same ``latent_dim_pi``, ``latent_dim_vf``,
    ``forward``, ``forward_actor``, ``forward_critic``).

    Args:
        local_obs_dim: the actor reads ``features[..., :local_obs_dim]``.
        critic_obs_dim: the critic reads ``features[..., :critic_obs_dim]``.
        net_arch: hidden layer sizes, a list for both nets or ``{"pi": [...], "vf": [...]}``.
        activation_fn: activation after each hidden layer.
    """

    def __init__(
        self,
        local_obs_dim: int,
        critic_obs_dim: int,
        net_arch: Union[list[int], dict[str, list[int]]],
        activation_fn: type[nn.Module],
    ):
        super().__init__()
        pi_arch, vf_arch = (net_arch.get("pi", []), net_arch.get("vf", [])) if isinstance(net_arch, dict) else (net_arch, net_arch)
        self.local_obs_dim = local_obs_dim
        self.critic_obs_dim = critic_obs_dim
        self.policy_net = nn.Sequential(*create_mlp(local_obs_dim, -1, list(pi_arch), activation_fn))
        self.value_net = nn.Sequential(*create_mlp(critic_obs_dim, -1, list(vf_arch), activation_fn))
        self.latent_dim_pi = pi_arch[-1] if pi_arch else local_obs_dim
        self.latent_dim_vf = vf_arch[-1] if vf_arch else critic_obs_dim

    def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """``(actor latent, critic latent)`` of a batch ``(batch, obs_dim)``."""
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        """Actor latent ``(batch, latent_dim_pi)`` from the local part only."""
        return self.policy_net(features[..., : self.local_obs_dim])

    def forward_critic(self, features: th.Tensor) -> th.Tensor:
        """Critic latent ``(batch, latent_dim_vf)``."""
        return self.value_net(features[..., : self.critic_obs_dim])


class MAPPOPolicy(ActorCriticPolicy):
    """SB3 ``ActorCriticPolicy`` whose actor sees only the local observation.

    Args:
        observation_space: ``Box`` of the centralised observation
            ``[local | global state | one-hot id]`` (see :func:`sb3_agv.mappo.make_vec_env`).
        action_space: ``Discrete(5)``.
        lr_schedule: learning-rate schedule (SB3 passes it).
        local_obs_dim: length of the local part (the env's ``obs_dim``, 132).
        critic: ``"central"`` (default): the critic reads the whole observation (MAPPO);
            ``"local"``: the critic reads the local part only (IPPO).
        net_arch: hidden layers, default ``{"pi": [64, 64], "vf": [64, 64]}`` (EPyMARL).
        activation_fn: default ``nn.ReLU`` (EPyMARL).
        kwargs: the other arguments of SB3's ``ActorCriticPolicy`` (``ortho_init``,
            ``optimizer_class``, ``optimizer_kwargs``, ...). The features extractor is the
            identity and shared; the split happens in :class:`LocalActorCentralCritic`.

    Raises:
        ValueError: an unknown ``critic``, or ``local_obs_dim`` not in ``1..obs_dim``.
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Discrete,
        lr_schedule,
        local_obs_dim: int,
        critic: Literal["central", "local"] = "central",
        net_arch: Union[list[int], dict[str, list[int]], None] = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        **kwargs,
    ):
        if critic not in CRITICS:
            raise ValueError(f"critic must be 'central' or 'local', got {critic!r}")
        obs_dim = int(observation_space.shape[0])
        if not 1 <= local_obs_dim <= obs_dim:
            raise ValueError(f"local_obs_dim must be in 1..{obs_dim} (the observation size), got {local_obs_dim}")
        self.local_obs_dim = int(local_obs_dim)
        self.critic = critic
        self.critic_obs_dim = obs_dim if critic == "central" else self.local_obs_dim
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=dict(DEFAULT_NET_ARCH) if net_arch is None else net_arch,
            activation_fn=activation_fn,
            **kwargs,
        )

    def greedy_actions(self, local_observations: np.ndarray) -> np.ndarray:
        """The actor's most likely action ``int64 (n,)`` for each of ``n`` AGVs' local
        observations ``(n, local_obs_dim)``: SB3's deterministic ``predict``, which reads no more
        of an observation than its local part."""
        if self.training:  # as predict does, but once: setting the mode walks every module
            self.set_training_mode(False)
        with th.no_grad():
            observations = th.as_tensor(local_observations, dtype=th.float32, device=self.device)
            features = self.extract_features(observations, self.pi_features_extractor)
            logits = self.action_net(self.mlp_extractor.forward_actor(features))
            # The mode of SB3's categorical distribution (the first argmax of torch's Categorical
            # probabilities, the same arithmetic), without building one each step.
            actions = th.softmax(logits - logits.logsumexp(dim=-1, keepdim=True), dim=-1).argmax(dim=-1)
        return actions.cpu().numpy().astype(np.int64)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = LocalActorCentralCritic(self.local_obs_dim, self.critic_obs_dim, self.net_arch, self.activation_fn)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(local_obs_dim=self.local_obs_dim, critic=self.critic)
        return data


class ActorFleetPolicy:
    """A trained MAPPO's actor driving a fleet greedily (the fleet-policy protocol of
    :func:`sb3_agv.evaluation.evaluate`). The actor reads each AGV's local observation alone,
    so the fleet may be of any size and on any map whose observations have the trained length;
    the critic, which reads the training fleet's state, is not needed to act.

    Built by :meth:`sb3_agv.MAPPO.policy_for` (and behind :meth:`sb3_agv.MAPPO.act`).

    Args:
        policy: the trained actor-critic.
        n_agents: AGVs of the fleet driven.
    """

    def __init__(self, policy: MAPPOPolicy, n_agents: int):
        self.policy, self.n_agents = policy, int(n_agents)

    def act(self, observations: np.ndarray, env_state: Optional[np.ndarray] = None, hidden: None = None,
            episode_start: bool = False) -> tuple[np.ndarray, None, None]:
        """Greedy actions of the fleet.

        Args:
            observations: float array ``(n_agents, local_obs_dim)``, the env's observations; the
                all-zero rows of AGVs that parked or left (``on_target="stay"`` / ``"finish"``)
                get an action too, which the env ignores.
            env_state: unused (the actor reads no state).
            hidden: recurrent state; the actor is feed-forward, so None in and out.
            episode_start: unused (no recurrent state to reset).

        Returns:
            ``(actions int64 (n_agents,), None, None)``: no scores, so the env's rule pool uses
            its fallback order.

        Raises:
            ValueError: observations of another shape.
        """
        observations = np.asarray(observations, dtype=np.float32)
        expected = (self.n_agents, self.policy.local_obs_dim)
        if observations.shape != expected:
            raise ValueError(f"observations must have shape {expected}, got {observations.shape}")
        return self.policy.greedy_actions(observations), None, None
