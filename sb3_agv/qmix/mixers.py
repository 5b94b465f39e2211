"""The mixers of QMIX and VDN: they turn the agents' chosen Q-values into the team value ``Q_tot``."""

from __future__ import annotations

import torch as th
from torch import nn
from torch.nn import functional as F

#: The mixer names ``QMixPolicy(mixer=...)`` accepts.
MIXERS = ("qmix", "vdn")


class QMixer(nn.Module):
    """QMIX's monotonic mixing network (Rashid et al. 2018).

    Hypernetworks of two layers map the global state to the weights of a two-layer mixing
    network over the agents' chosen Q-values; the weights pass through ``abs`` so that
    ``dQ_tot / dQ_i >= 0`` for every agent, and a state value ``V(s)`` gives the final bias.

    Args:
        n_agents: number of agents.
        state_dim: length of the global state.
        mixing_embed_dim: width of the mixing network's hidden layer (32).
        hypernet_embed: width of the hypernetworks' hidden layer (64).
    """

    def __init__(self, n_agents: int, state_dim: int, mixing_embed_dim: int = 32, hypernet_embed: int = 64):
        super().__init__()
        self.n_agents, self.state_dim, self.embed_dim = n_agents, state_dim, mixing_embed_dim
        self.hyper_w1 = nn.Sequential(
            nn.Linear(state_dim, hypernet_embed), nn.ReLU(), nn.Linear(hypernet_embed, mixing_embed_dim * n_agents)
        )
        self.hyper_b1 = nn.Linear(state_dim, mixing_embed_dim)
        self.hyper_w2 = nn.Sequential(
            nn.Linear(state_dim, hypernet_embed), nn.ReLU(), nn.Linear(hypernet_embed, mixing_embed_dim)
        )
        self.state_value = nn.Sequential(
            nn.Linear(state_dim, mixing_embed_dim), nn.ReLU(), nn.Linear(mixing_embed_dim, 1)
        )

    def forward(self, agent_qs: th.Tensor, states: th.Tensor) -> th.Tensor:
        """Mix ``agent_qs (..., n)`` under ``states (..., state_dim)`` into ``Q_tot (...)``."""
        lead = agent_qs.shape[:-1]
        qs = agent_qs.reshape(-1, self.n_agents, 1)
        s = states.reshape(-1, self.state_dim)
        w1 = th.abs(self.hyper_w1(s)).view(-1, self.n_agents, self.embed_dim)
        # Row-wise vector-matrix products as multiply-and-sum: faster than bmm on tiny matrices.
        hidden = F.elu((qs * w1).sum(dim=1) + self.hyper_b1(s))
        w2 = th.abs(self.hyper_w2(s))
        return ((hidden * w2).sum(dim=1) + self.state_value(s).squeeze(-1)).view(lead)


class VDNMixer(nn.Module):
    """VDN's mixer (Sunehag et al. 2018): ``Q_tot`` is the sum of the agents' Q-values."""

    def forward(self, agent_qs: th.Tensor, states: th.Tensor) -> th.Tensor:
        """Sum ``agent_qs (..., n)`` over agents; ``states`` is ignored."""
        return agent_qs.sum(dim=-1)
