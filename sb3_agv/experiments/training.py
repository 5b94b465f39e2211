"""How a run trains and records each learned method, through the methods' own APIs.

* QMIX, its ablation arms and VDN: ``QMIX.from_preset(method, layout, seed=..., **overrides)``
  with ``learn(total_episodes=..., log_interval=1)``; the model's SB3 logger writes one row of
  ``progress.csv`` per episode through :class:`ProgressFormat` (the logger keys
  ``rollout/team_reward``, ``rollout/success``, ... that QMIX records per episode).
  The run's env options (``spec.env_kwargs``) go to ``from_preset``'s ``env_kwargs``.
* MAPPO: ``MAPPO_SETTINGS["mappo"].make_model(env, ...)`` of :mod:`sb3_agv.mappo` with
  ``learn(total_episodes=...)``; :class:`MAPPOProgress` turns the per-AGV episode ends of its
  vector env into one row per fleet episode. Its env gets the run's env options too.

The trained model is then evaluated by :mod:`sb3_agv.experiments.rollout`.

Reward distance: each method's entry in :data:`sb3_agv.methods.METHODS` says it (the ablation
arms fix it; MAPPO, like QMIX and VDN, gets the conventional Manhattan distance, having none
of the paper's A* components).
"""

from __future__ import annotations

import copy
import csv
import inspect
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import KVWriter, Logger

from sb3_agv.envs.warehouse import WarehouseEnv, make_env
from sb3_agv.experiments.metrics import PROGRESS_COLUMNS
from sb3_agv.experiments.runs import MODEL_FILE, PROGRESS_FILE, RunSpec
from sb3_agv.mappo import MAPPO, MAPPO_SETTINGS, fleet_copies
from sb3_agv.methods import MAPPO_FAMILY, get_method
from sb3_agv.qmix import QMIX

#: Torch device of a run unless its hyperparameters name one: these small networks train
#: fastest on one CPU core, and the CPU makes a seed's run reproducible.
DEFAULT_DEVICE = "cpu"

#: ``progress.csv`` column for each QMIX logger key.
_QMIX_KEYS = {
    "time/episodes": "episode",
    "rollout/team_reward": "team_reward",
    "rollout/success": "success",
    "rollout/arrivals": "arrivals",
    "rollout/ep_length": "length",
    "rollout/epsilon": "epsilon",
    "train/loss": "loss",
    "rollout/oracle_queries": "oracle_queries",
    "time/time_elapsed": "wall_time",
    "rollout/deliveries": "deliveries",
}
#: Keys a dump may lack: the loss before learning starts, deliveries outside lifelong episodes.
_OPTIONAL_QMIX_KEYS = ("train/loss", "rollout/deliveries")


class ProgressWriter:
    """Appends rows to a ``progress.csv`` (header first; flushed per row so a killed run
    leaves every finished episode on disk).

    Args:
        path: the file to create.
    """

    def __init__(self, path: Path):
        self.handle = open(path, "w", newline="")
        self.writer = csv.DictWriter(self.handle, fieldnames=PROGRESS_COLUMNS)
        self.writer.writeheader()
        self.rows = 0

    def write(self, row: dict[str, Any]) -> None:
        """Write one episode; missing or None values become empty cells.

        Raises:
            ValueError: a key that is not a progress column.
        """
        unknown = set(row) - set(PROGRESS_COLUMNS)
        if unknown:
            raise ValueError(f"progress row has unknown column(s) {', '.join(sorted(unknown))}")
        self.writer.writerow({name: _cell(row.get(name)) for name in PROGRESS_COLUMNS})
        self.handle.flush()
        self.rows += 1

    def close(self) -> None:
        """Close the file."""
        self.handle.close()


def _cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, (bool, np.bool_)):
        return str(int(value))
    return repr(float(value)) if isinstance(value, (float, np.floating)) else str(value)


class ProgressFormat(KVWriter):
    """An SB3 logger output format that writes each dump of a QMIX model's logger as a row
    of ``progress.csv``; with ``learn(log_interval=1)`` there is one dump per episode.

    Args:
        writer: the progress file.
    """

    def __init__(self, writer: ProgressWriter):
        self.progress = writer

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, tuple[str, ...]], step: int = 0) -> None:
        """Write the episode's row from the logger's key-values.

        Raises:
            KeyError: the dump lacks a per-episode key that every QMIX episode records.
        """
        missing = [key for key in _QMIX_KEYS if key not in key_values and key not in _OPTIONAL_QMIX_KEYS]
        if missing:
            raise KeyError(f"QMIX's logger dump lacks {', '.join(missing)}: is learn(log_interval=1) in use?")
        self.progress.write({column: key_values.get(key) for key, column in _QMIX_KEYS.items()})

    def close(self) -> None:
        """Close the progress file."""
        self.progress.close()


class MAPPOProgress(BaseCallback):
    """Records MAPPO's fleet episodes as rows of ``progress.csv``.

    One SB3 env entry is one AGV of one env copy; a copy's episode ends when its entries are
    done together. The row's team reward is the sum of the AGVs' episode returns (VecMonitor's
    ``info["episode"]["r"]``), success, arrivals and length come from the warehouse env's
    episode-end info, the loss is PPO's ``train/loss`` of the latest update (empty before the
    first), the oracle queries are the copy's lookups since its previous episode ended.

    Args:
        writer: the progress file.
        total_episodes: rows to write at most (the training budget).
    """

    def __init__(self, writer: ProgressWriter, total_episodes: int):
        super().__init__()
        self.progress = writer
        self.total_episodes = int(total_episodes)

    def _on_training_start(self) -> None:
        self.fleet = fleet_copies(self.model.env)
        self.queries = np.array([entry.unwrapped.oracle.queries for entry in self.fleet.copies], dtype=np.int64)
        self.reset_queries = _reset_queries(self.fleet.copies[0].unwrapped)
        self.start = time.perf_counter()

    def _on_step(self) -> bool:
        n_agents = self.fleet.n_agents
        dones = np.asarray(self.locals["dones"]).reshape(-1, n_agents)
        infos = self.locals["infos"]
        for index in np.flatnonzero(dones[:, 0]):
            if self.progress.rows >= self.total_episodes:
                break
            first = index * n_agents
            agent_infos = infos[first : first + n_agents]
            summary = agent_infos[0]
            queries = self.fleet.copies[index].unwrapped.oracle.queries
            self.progress.write(
                {
                    "episode": self.progress.rows + 1,
                    "team_reward": float(sum(info["episode"]["r"] for info in agent_infos)),
                    "success": bool(summary["success"]),
                    "arrivals": int(summary["arrivals"]),
                    "length": int(summary["length"]),
                    "loss": self.model.logger.name_to_value.get("train/loss"),
                    "oracle_queries": int(queries - self.queries[index] - self.reset_queries),
                    "wall_time": time.perf_counter() - self.start,
                    "deliveries": summary.get("deliveries"),
                }
            )
            self.queries[index] = queries
        return True


def _reset_queries(env: WarehouseEnv) -> int:
    """Oracle lookups one ``reset`` of ``env`` makes (its default time limit is a distance).

    SuperSuit resets a copy inside the step that ends its episode, so the lookups counted
    between two episode ends include one reset; QMIX counts from after the reset, and so
    does :class:`MAPPOProgress` by subtracting this.
    """
    probe = copy.deepcopy(env)
    before = probe.oracle.queries
    probe.reset()
    return probe.oracle.queries - before


def accepted_settings(method: str) -> frozenset[str]:
    """The settings a learned method's run takes: its algorithm's constructor arguments
    (VDN's are QMIX's, whose mixer it replaces by the sum), less the policy, the env and the
    seed, which the run gives (the seed is the run's own, ``--seeds``), and SB3's private ones."""
    get_method(method)  # raises ValueError for an unknown name
    algorithm = MAPPO if method in MAPPO_FAMILY else QMIX
    names = inspect.signature(algorithm.__init__).parameters
    return frozenset(name for name in names if not name.startswith("_")) - {"self", "policy", "env", "seed"}


def check_settings(spec: RunSpec) -> None:
    """Raise ``TypeError`` naming each of a learned run's settings that its method does not take."""
    accepted = accepted_settings(spec.method)
    unknown = sorted(set(spec.hyperparameters) - accepted)
    if unknown:
        raise TypeError(
            f"{spec.method} ({spec.method_entry.algorithm}) takes no setting {', '.join(map(repr, unknown))}; "
            f"it takes: {', '.join(sorted(accepted))}"
        )


def train_and_record(spec: RunSpec, folder: Path):
    """Train the run's learned method, writing ``progress.csv`` and ``model.zip`` to ``folder``.

    Returns:
        the trained model.
    """
    torch.set_num_threads(1)
    writer = ProgressWriter(folder / PROGRESS_FILE)
    try:
        if spec.method in MAPPO_FAMILY:
            model = _train_mappo(spec, writer)
        else:
            model = _train_qmix(spec, writer)
    finally:
        writer.close()
    if writer.rows != spec.episodes:
        raise RuntimeError(f"{spec.method} on {spec.layout}: recorded {writer.rows} episodes, expected {spec.episodes}")
    model.save(folder / MODEL_FILE)
    return model


def _train_qmix(spec: RunSpec, writer: ProgressWriter):
    settings = {"device": DEFAULT_DEVICE, **spec.hyperparameters}
    model = QMIX.from_preset(spec.method, spec.layout, env_kwargs=dict(spec.env_kwargs), seed=spec.seed, **settings)
    model.set_logger(Logger(folder=None, output_formats=[ProgressFormat(writer)]))
    model.learn(total_episodes=spec.episodes, log_interval=1)
    return model


def _train_mappo(spec: RunSpec, writer: ProgressWriter):
    env = make_env(spec.layout, reward_distance=spec.method_entry.reward_distance, seed=spec.seed, **spec.env_kwargs)
    settings = {"device": DEFAULT_DEVICE, **spec.hyperparameters}
    model = MAPPO_SETTINGS[spec.method].make_model(env, seed=spec.seed, **settings)
    # progress goes through the callback; a logger of its own keeps SB3 from making a
    # dated folder in the system's temporary directory for every run
    model.set_logger(Logger(folder=None, output_formats=[]))
    model.learn(total_episodes=spec.episodes, callback=MAPPOProgress(writer, spec.episodes))
    return model
