"""QMIX and VDN as Stable-Baselines3 off-policy algorithms, with the paper's A*-distance-guided
exploration (``from sb3_agv import QMIX, VDN``)."""

from sb3_agv.qmix.buffers import Episode, EpisodeBatch, EpisodeRecorder, EpisodeReplayBuffer
from sb3_agv.qmix.callbacks import EpisodeProgressBar, FleetEvalCallback
from sb3_agv.qmix.exploration import LinearEpsilon, epsilon_greedy, guidance, guidance_for
from sb3_agv.qmix.policies import AgentNetwork, QMixer, QMixPolicy, VDNMixer
from sb3_agv.qmix.qmix import PRESET_NAMES, PRESETS, QMIX, VDN, FleetEnvs, Preset, PresetMismatchError

__all__ = [
    "AgentNetwork",
    "Episode",
    "EpisodeBatch",
    "EpisodeProgressBar",
    "EpisodeRecorder",
    "EpisodeReplayBuffer",
    "FleetEnvs",
    "FleetEvalCallback",
    "LinearEpsilon",
    "PRESETS",
    "PRESET_NAMES",
    "Preset",
    "PresetMismatchError",
    "QMIX",
    "QMixPolicy",
    "QMixer",
    "VDN",
    "VDNMixer",
    "epsilon_greedy",
    "guidance",
    "guidance_for",
]
