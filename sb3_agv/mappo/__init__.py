"""MAPPO baseline: SB3 PPO with one policy shared by every AGV over SuperSuit vector envs,
with a centralised critic (``critic="central"``) or a local one (``critic="local"``, IPPO)."""

from sb3_agv.mappo.mappo import MAPPO, MAPPO_SETTINGS, PAPER_EPISODES, MAPPOSettings, StopAfterEpisodes
from sb3_agv.mappo.policies import ActorFleetPolicy, LocalActorCentralCritic, MAPPOPolicy
from sb3_agv.mappo.vec_env import (
    CentralisedObservations,
    EpisodeEndInfos,
    FleetAttributes,
    ParkedAgents,
    SeededVecEnv,
    TeamReward,
    centralised_observations,
    fleet_copies,
    make_vec_env,
)

__all__ = [
    "MAPPO",
    "ActorFleetPolicy",
    "MAPPO_SETTINGS",
    "MAPPOPolicy",
    "MAPPOSettings",
    "PAPER_EPISODES",
    "CentralisedObservations",
    "EpisodeEndInfos",
    "FleetAttributes",
    "LocalActorCentralCritic",
    "ParkedAgents",
    "SeededVecEnv",
    "StopAfterEpisodes",
    "TeamReward",
    "centralised_observations",
    "fleet_copies",
    "make_vec_env",
]
