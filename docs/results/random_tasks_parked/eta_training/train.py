"""The random-task plan's A*-QMIX around parked AGVs, trained with another weight of G.

    python docs/results/random_tasks_parked/eta_training/train.py ETA LAYOUT SEED FOLDER

The run is the one ``sb3-agv sweep --preset random-tasks --env distance_map=parked --layouts
LAYOUT --methods astar-qmix --seeds SEED`` makes, with ``eta`` (0.1 in the plan, the paper's)
replaced by ETA for training and test alike; FOLDER gets its files as a sweep writes them
(its ``config.json`` records the eta).
"""

import dataclasses
import sys

import torch

from sb3_agv.experiments.plans import get_plan
from sb3_agv.experiments.worker import execute_run

eta, layout, seed, folder = float(sys.argv[1]), sys.argv[2], int(sys.argv[3]), sys.argv[4]
plan = get_plan("random-tasks").with_env_options({"distance_map": "parked"})
(spec,) = plan.runs([layout], ["astar-qmix"], [seed])
spec = dataclasses.replace(spec, hyperparameters={**spec.hyperparameters, "eta": eta})
torch.set_num_threads(1)
print(execute_run(spec, folder))
