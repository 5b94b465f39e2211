"""VDN on simple under the paper plan's settings, with one thing changed, written like a sweep run.

    python docs/results/fidelity/vdn_probes/probe.py VARIANT SEED FOLDER

VARIANT:
  ``parked-out``: parked AGVs' Q-values are left out of the sum (zero), in Q_tot and in the
  TD target, instead of their Q-value of the all-zero observation (the default, as EPyMARL
  keeps dead agents in its mixer).
  ``nothing``: ``on_target="nothing"`` (AGVs stay in play on their goals) instead of ``"stay"``.
  ``state-bias``: ``Q_tot = sum_i Q_i + V(s)``, with the state-value network QMIX's mixer ends
  with, so that the team's future return need not be split among the AGVs still driving.
FOLDER gets the run's files (``progress.csv``, ``eval.json``, ...), as ``sb3-agv sweep`` writes them.
"""

import dataclasses
import sys

import torch

from sb3_agv.envs.actions import STOP
from sb3_agv.experiments.plans import get_plan
from sb3_agv.experiments.worker import execute_run
from sb3_agv.qmix import learner, policies

variant, seed, folder = sys.argv[1], int(sys.argv[2]), sys.argv[3]
(spec,) = get_plan("paper").runs(["simple"], ["vdn"], [seed])  # the paper plan's VDN run
if variant == "parked-out":
    agent_q = learner.packed_q

    def packed_q_without_parked(agent, batch):
        """The agent network's Q-values, zero for AGVs that only may stop (parked ones)."""
        acting = batch.available[..., :STOP].any(dim=-1)
        return agent_q(agent, batch) * acting[..., None]

    learner.packed_q = packed_q_without_parked  # the TD loss and the target cache both call it
elif variant == "state-bias":

    class SumPlusStateValue(torch.nn.Module):
        """VDN's sum plus a state value ``V(s)``."""

        def __init__(self, state_value):
            super().__init__()
            self.state_value = state_value

        def forward(self, agent_qs, states):
            return agent_qs.sum(dim=-1) + self.state_value(states).squeeze(-1)

    def sum_plus_state_value(policy):
        k = policy.net_kwargs
        qmixer = policies.QMixer(policy.n_agents, policy.state_dim, k["mixing_embed_dim"], k["hypernet_embed"])
        return SumPlusStateValue(qmixer.state_value)

    policies.QMixPolicy._make_mixer = sum_plus_state_value  # builds the mixer and its target copy
elif variant == "nothing":
    spec = dataclasses.replace(spec, env_kwargs={**spec.env_kwargs, "on_target": "nothing"})
else:
    raise SystemExit(f"unknown variant {variant!r}; expected parked-out, nothing or state-bias")
torch.set_num_threads(1)
print(execute_run(spec, folder))
