"""MAPPO on the paper plan's world with either reward distance, the sweep's budget (2000 episodes).

    python docs/results/fidelity/mappo_reward_distance/probe.py LAYOUT DISTANCE SEED >> results.jsonl

DISTANCE is the env's reward distance: "manhattan" (the registry's MAPPO, as the paper's final
rewards imply) or "astar". Prints one JSON line: the greedy test and the CPU seconds.
"""

import json
import sys
import time

import torch

from sb3_agv.envs import make_env
from sb3_agv.evaluation import evaluate
from sb3_agv.experiments.plans import PAPER_ENV
from sb3_agv.mappo import MAPPO_SETTINGS

torch.set_num_threads(1)
layout, distance, seed = sys.argv[1], sys.argv[2], int(sys.argv[3])
env = make_env(layout, reward_distance=distance, seed=seed, **PAPER_ENV)
model = MAPPO_SETTINGS["mappo"].make_model(env, seed=seed)
start = time.process_time()
model.learn(total_episodes=2000)
result = evaluate(model, make_env(layout, seed=seed, **PAPER_ENV), n_episodes=1, seed=seed)
print(json.dumps({"layout": layout, "reward_distance": distance, "seed": seed, "success": result.success_rate,
                  "arrival": result.arrival_rate, "makespan": result.makespan, "cpu": time.process_time() - start}))
