"""The agent network of QMIX and VDN and the policy that holds it with the mixer and the target copies.

Shapes used throughout: ``B`` episodes in a batch, ``T`` time steps, ``n`` agents, ``A = 5``
actions, ``H`` the agent network's hidden size.
"""

from __future__ import annotations

import math
from typing import Any, Literal, Optional, Sequence

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import Schedule
from torch import nn
from torch.nn import functional as F

from sb3_agv.qmix.mixers import MIXERS, QMixer, VDNMixer
from sb3_agv.qmix.packing import NO_ACTION, packed_layout, unpack


class AgentNetwork(nn.Module):
    """The agent network shared by all AGVs (parameter sharing): MLP -> GRU -> Q-values.

    The input of AGV i at time t is its observation, optionally with the one-hot of its
    previous executed action and the one-hot of its agent id. The first layer is one linear
    map over that concatenation, stored as a ``Linear`` on the observation plus one embedding
    row per previous action and per agent id (a linear map of a one-hot vector is a row
    lookup), so the one-hot inputs are never built. It is initialised as a single ``Linear``
    over the whole input would be.

    Args:
        obs_dim: length of one AGV's observation.
        n_agents: number of AGVs (size of the id one-hot).
        n_actions: number of actions (5).
        hidden_dim: width of the MLP layer and of the GRU (64).
        use_rnn: ``True`` for the GRU; ``False`` replaces it by a ``Linear`` + ReLU layer, a
            feed-forward agent that ignores history.
        obs_last_action: feed the previous executed action.
        obs_agent_id: feed the agent id.
    """

    def __init__(
        self,
        obs_dim: int,
        n_agents: int,
        n_actions: int = 5,
        hidden_dim: int = 64,
        use_rnn: bool = True,
        obs_last_action: bool = True,
        obs_agent_id: bool = True,
    ):
        super().__init__()
        self.obs_dim, self.n_agents, self.n_actions, self.hidden_dim = obs_dim, n_agents, n_actions, hidden_dim
        self.use_rnn, self.obs_last_action, self.obs_agent_id = use_rnn, obs_last_action, obs_agent_id
        self.obs_in = nn.Linear(obs_dim, hidden_dim)
        self.last_action_in = nn.Embedding(n_actions + 1, hidden_dim, padding_idx=NO_ACTION) if obs_last_action else None
        self.agent_id_in = nn.Embedding(n_agents, hidden_dim) if obs_agent_id else None
        fan_in = obs_dim + (n_actions if obs_last_action else 0) + (n_agents if obs_agent_id else 0)
        bound = 1.0 / math.sqrt(fan_in)
        with th.no_grad():
            for table in (self.obs_in, self.last_action_in, self.agent_id_in):
                for weight in table.parameters() if table is not None else ():
                    weight.uniform_(-bound, bound)
            if self.last_action_in is not None:
                self.last_action_in.weight[NO_ACTION].zero_()
        real_action_rows = th.ones(n_actions + 1, 1)
        real_action_rows[NO_ACTION] = 0.0
        self.register_buffer("_real_action_rows", real_action_rows, persistent=False)
        self.rnn = nn.GRU(hidden_dim, hidden_dim, batch_first=True) if use_rnn else nn.Linear(hidden_dim, hidden_dim)
        self.q_out = nn.Linear(hidden_dim, n_actions)
        self._table: Optional[th.Tensor] = None
        self._table_key: Optional[tuple] = None

    def _input_table(self) -> th.Tensor:
        """The one-hot part of the first layer: one bias row per (previous action, agent id) pair.

        Acting without gradients reuses the table while the parameters stay unchanged (their
        in-place version counters tell), so a collected step pays one row lookup for it.
        """
        tables = [table.weight for table in (self.last_action_in, self.agent_id_in) if table is not None]
        key = (self.obs_in.bias.device, *(t._version for t in (self.obs_in.bias, *tables)))
        cached = not th.is_grad_enabled()
        if cached and self._table_key == key:
            return self._table
        rows = self.obs_in.bias
        if self.last_action_in is not None:
            rows = rows + self.last_action_in.weight * self._real_action_rows  # NO_ACTION stays a zero one-hot
        if self.agent_id_in is not None:
            rows = (rows[:, None] if self.last_action_in is not None else rows) + self.agent_id_in.weight
        rows = rows.reshape(-1, self.hidden_dim)
        if cached:
            self._table, self._table_key = rows, key
        return rows

    def _embed(self, obs: th.Tensor, last_actions: Optional[th.Tensor], agent_ids: Optional[th.Tensor]) -> th.Tensor:
        # A linear map of a one-hot vector is a row lookup: one table row per input.
        rows = self._input_table()
        index = None
        if self.last_action_in is not None:
            index = last_actions
        if self.agent_id_in is not None:
            index = agent_ids if index is None else last_actions * self.n_agents + agent_ids
        x = th.mm(obs, self.obs_in.weight.t())
        x = x + (rows[0] if index is None else rows[index])
        return F.relu(x, inplace=True)

    def initial_hidden(self, batch: int, device: th.device) -> th.Tensor:
        """Zero recurrent state for ``batch`` agent rows, ``(batch, H)``."""
        return th.zeros(batch, self.hidden_dim, device=device)

    def step(self, obs: th.Tensor, last_actions: th.Tensor, agent_ids: th.Tensor, hidden: th.Tensor):
        """One decision step for a flat batch of agent rows.

        Args:
            obs: ``(N, obs_dim)`` float.
            last_actions: ``(N,)`` long, previous executed action or :data:`NO_ACTION`.
            agent_ids: ``(N,)`` long.
            hidden: ``(N, H)`` recurrent state.

        Returns:
            ``(q_values (N, A), next_hidden (N, H))``; the feed-forward agent returns
            ``hidden`` unchanged.
        """
        x = self._embed(obs, last_actions, agent_ids)
        if self.use_rnn:
            # One GRU step with the layer's own weights (cheaper than a length-1 sequence).
            rnn = self.rnn
            next_hidden = th.gru_cell(x, hidden, rnn.weight_ih_l0, rnn.weight_hh_l0, rnn.bias_ih_l0, rnn.bias_hh_l0)
            return self.q_out(next_hidden), next_hidden
        return self.q_out(F.relu(self.rnn(x))), hidden

    def packed(
        self, obs: th.Tensor, last_actions: th.Tensor, agent_ids: th.Tensor, batch_sizes: Sequence[int]
    ) -> th.Tensor:
        """Q-values of whole episodes given as packed sequences, for training.

        Only real steps are computed. The GRU runs one cell step per time step on the
        sequences still running (this loop is also faster than ``nn.GRU`` on the CPU, whose
        packed-sequence backward grows with the square of the length).

        Args:
            obs: ``(N, obs_dim)``, every real step of every agent's sequence in packed order
                (time-major; within a time step the running sequences, longest first; see
                :func:`sb3_agv.qmix.packing.packed_layout`).
            last_actions: ``(N,)`` long, previous executed action of each step.
            agent_ids: ``(N,)`` long.
            batch_sizes: sequences running at each time step.

        Returns:
            ``(N, A)`` Q-values in the same order.
        """
        x = self._embed(obs, last_actions, agent_ids)
        if not self.use_rnn:
            return self.q_out(F.relu(self.rnn(x)))
        rnn = self.rnn
        hidden = x.new_zeros(int(batch_sizes[0]), self.hidden_dim)
        outputs = []
        for x_t in th.split(x, list(batch_sizes)):
            hidden = th.gru_cell(
                x_t, hidden[: x_t.shape[0]], rnn.weight_ih_l0, rnn.weight_hh_l0, rnn.bias_ih_l0, rnn.bias_hh_l0
            )
            outputs.append(hidden)
        return self.q_out(th.cat(outputs))

    def sequence(self, obs: th.Tensor, last_actions: th.Tensor, lengths: Optional[th.Tensor] = None) -> th.Tensor:
        """Q-values of whole padded episodes from their first step (see :meth:`packed`).

        Args:
            obs: ``(B, T, n, obs_dim)``.
            last_actions: ``(B, T, n)`` long.
            lengths: ``(B,)`` number of real steps of each episode (default: all ``T``).

        Returns:
            ``(B, T, n, A)`` Q-values, zero past each episode's length.
        """
        b, t, n, _ = obs.shape
        lengths = np.full(b, t) if lengths is None else lengths.cpu().numpy()
        layout = packed_layout(lengths, t, n)
        flat = th.as_tensor(layout.flat_index(t), device=obs.device)
        q = self.packed(obs.reshape(b * t * n, -1)[flat], last_actions.reshape(-1)[flat], flat % n, layout.batch_sizes)
        return unpack(q, flat, (b, t, n))


class QMixPolicy(BasePolicy):
    """Agent network, mixer, their target copies and the optimizer of QMIX / VDN.

    Args:
        observation_space: one AGV's observation space (a ``Box`` of shape ``(obs_dim,)``).
        action_space: one AGV's action space, ``Discrete(5)``.
        lr_schedule: learning-rate schedule; ``lr_schedule(1)`` is the initial rate.
        n_agents: number of AGVs.
        state_dim: length of the global state fed to the mixer.
        mixer: ``"qmix"`` (monotonic hypernetwork mixer) or ``"vdn"`` (sum).
        hidden_dim: agent network width (64).
        use_rnn: GRU agent (``True``) or feed-forward agent.
        obs_last_action: feed each agent its previous executed action.
        obs_agent_id: feed each agent its id.
        mixing_embed_dim: QMIX mixing width (32).
        hypernet_embed: QMIX hypernetwork width (64).
        optimizer_class: optimizer (Adam).
        optimizer_kwargs: extra optimizer arguments, learning rate excluded.

    Raises:
        ValueError: on an unknown mixer, a non-``Discrete`` action space, a non-flat
            observation space or non-positive sizes.
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Discrete,
        lr_schedule: Schedule,
        n_agents: int,
        state_dim: int,
        mixer: Literal["qmix", "vdn"] = "qmix",
        hidden_dim: int = 64,
        use_rnn: bool = True,
        obs_last_action: bool = True,
        obs_agent_id: bool = True,
        mixing_embed_dim: int = 32,
        hypernet_embed: int = 64,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: Optional[dict[str, Any]] = None,
    ):
        super().__init__(
            observation_space, action_space, optimizer_class=optimizer_class, optimizer_kwargs=optimizer_kwargs
        )
        if mixer not in MIXERS:
            raise ValueError(f"mixer must be one of {MIXERS}, got {mixer!r}")
        if not isinstance(action_space, spaces.Discrete):
            raise ValueError(f"QMixPolicy needs a Discrete action space, got {action_space}")
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(f"QMixPolicy needs a flat Box observation space, got {observation_space}")
        for name, value in (("n_agents", n_agents), ("state_dim", state_dim), ("hidden_dim", hidden_dim),
                            ("mixing_embed_dim", mixing_embed_dim), ("hypernet_embed", hypernet_embed)):
            if int(value) < 1:
                raise ValueError(f"{name} must be a positive integer, got {value}")
        self.n_agents, self.state_dim = int(n_agents), int(state_dim)
        self.net_kwargs = dict(
            mixer=mixer,
            hidden_dim=int(hidden_dim),
            use_rnn=bool(use_rnn),
            obs_last_action=bool(obs_last_action),
            obs_agent_id=bool(obs_agent_id),
            mixing_embed_dim=int(mixing_embed_dim),
            hypernet_embed=int(hypernet_embed),
        )
        self._build(lr_schedule)

    def _make_agent(self) -> AgentNetwork:
        k = self.net_kwargs
        return AgentNetwork(
            int(self.observation_space.shape[0]),
            self.n_agents,
            int(self.action_space.n),
            k["hidden_dim"],
            k["use_rnn"],
            k["obs_last_action"],
            k["obs_agent_id"],
        )

    def _make_mixer(self) -> nn.Module:
        k = self.net_kwargs
        if k["mixer"] == "vdn":
            return VDNMixer()
        return QMixer(self.n_agents, self.state_dim, k["mixing_embed_dim"], k["hypernet_embed"])

    def _build(self, lr_schedule: Schedule) -> None:
        self.agent, self.mixer = self._make_agent(), self._make_mixer()
        self.agent_target, self.mixer_target = self._make_agent(), self._make_mixer()
        self.update_target()
        for param in [*self.agent_target.parameters(), *self.mixer_target.parameters()]:
            param.requires_grad_(False)
        self.optimizer = self.optimizer_class(  # type: ignore[call-arg]
            self.trainable_parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def trainable_parameters(self) -> list[nn.Parameter]:
        """Parameters of the online agent network and mixer (what the optimizer updates)."""
        return [*self.agent.parameters(), *self.mixer.parameters()]

    def update_target(self) -> None:
        """Hard update: copy the online agent network and mixer into the target copies."""
        self.agent_target.load_state_dict(self.agent.state_dict())
        self.mixer_target.load_state_dict(self.mixer.state_dict())

    def initial_hidden(self, batch: int) -> th.Tensor:
        """Zero recurrent state for ``batch`` agent rows, ``(batch, H)``, on the policy's device."""
        return self.agent.initial_hidden(batch, self.device)

    def forward(self, obs: th.Tensor, deterministic: bool = True) -> th.Tensor:
        """Greedy actions, see :meth:`_predict`."""
        return self._predict(obs, deterministic)

    def _predict(self, observation: th.Tensor, deterministic: bool = True) -> th.Tensor:
        """Greedy actions of a fleet at the first step of an episode (no history, no previous action).

        Args:
            observation: ``(n_agents, obs_dim)``, one row per AGV in agent order.

        Returns:
            ``(n_agents,)`` long. Recurrent driving over a whole episode goes through
            :meth:`sb3_agv.qmix.QMIX.predict`, which carries the hidden state.
        """
        obs = observation.reshape(-1, self.n_agents, observation.shape[-1])
        rows = obs.shape[0] * self.n_agents
        last = th.full((rows,), NO_ACTION, dtype=th.long, device=obs.device)
        ids = th.arange(self.n_agents, device=obs.device).repeat(obs.shape[0])
        q, _ = self.agent.step(obs.reshape(rows, -1).float(), last, ids, self.initial_hidden(rows))
        return q.argmax(dim=-1)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                lr_schedule=self._dummy_schedule,
                n_agents=self.n_agents,
                state_dim=self.state_dim,
                optimizer_class=self.optimizer_class,
                optimizer_kwargs=self.optimizer_kwargs,
                **self.net_kwargs,
            )
        )
        data.pop("normalize_images", None)
        return data

    def set_training_mode(self, mode: bool) -> None:
        """Train or eval mode for the online networks (the targets stay in eval mode)."""
        self.agent.train(mode)
        self.mixer.train(mode)
        self.training = mode
