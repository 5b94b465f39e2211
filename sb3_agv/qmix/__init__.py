"""QMIX and VDN as Stable-Baselines3 off-policy algorithms, with the paper's A*-distance-guided
exploration (``from sb3_agv import QMIX, VDN``).

Modules by role: :mod:`.qmix` (the algorithms), :mod:`.runner` (env copies in lockstep and
episode collection), :mod:`.controller` (observations to scores and actions),
:mod:`.learner` (TD loss and targets), :mod:`.buffers` (episode storage), :mod:`.policies`
and :mod:`.mixers` (networks), :mod:`.exploration` (epsilon and the guidance G),
:mod:`.presets` (the ablation arms of ``QMIX.from_preset``).
"""

from sb3_agv.qmix.buffers import Episode, EpisodeBatch, EpisodeRecorder, EpisodeReplayBuffer
from sb3_agv.qmix.callbacks import EpisodeProgressBar
from sb3_agv.qmix.controller import FleetController, FleetPolicy, FleetState, executed_actions
from sb3_agv.qmix.exploration import LinearEpsilon, epsilon_greedy, guidance
from sb3_agv.qmix.learner import QLearner, TargetQCache, td_lambda_targets, td_loss
from sb3_agv.qmix.mixers import QMixer, VDNMixer
from sb3_agv.qmix.policies import AgentNetwork, QMixPolicy
from sb3_agv.qmix.presets import ABLATION_ARMS, PresetMismatchError
from sb3_agv.qmix.qmix import QMIX, VDN
from sb3_agv.qmix.runner import EpisodeRunner, FleetEnvs

__all__ = [
    "ABLATION_ARMS",
    "AgentNetwork",
    "Episode",
    "EpisodeBatch",
    "EpisodeProgressBar",
    "EpisodeRecorder",
    "EpisodeReplayBuffer",
    "EpisodeRunner",
    "FleetController",
    "FleetPolicy",
    "FleetEnvs",
    "FleetState",
    "LinearEpsilon",
    "PresetMismatchError",
    "QLearner",
    "QMIX",
    "QMixPolicy",
    "QMixer",
    "TargetQCache",
    "VDN",
    "VDNMixer",
    "epsilon_greedy",
    "executed_actions",
    "guidance",
    "td_lambda_targets",
    "td_loss",
]
