"""The learning-rate probe behind docs/paper_fidelity.md: A*-QMIX, seed 0, 2000 episodes, in the
paper plan's world (AGVs park at their goals, 100-step episodes) at another learning rate.

    python docs/results/fidelity/lr_1e-4/lr_probe.py large 1e-4 large-astar-qmix.json
"""

import json
import sys
import time

import numpy as np
import torch as th

from sb3_agv import QMIX
from sb3_agv.evaluation import evaluate
from sb3_agv.experiments.plans import PAPER_ENV

th.set_num_threads(1)
layout, learning_rate, out = sys.argv[1], float(sys.argv[2]), sys.argv[3]
model = QMIX.from_preset("astar-qmix", layout, env_kwargs=dict(PAPER_ENV), seed=0, learning_rate=learning_rate,
                         device="cpu")
start = time.process_time()
model.learn(total_episodes=2000)
cpu = time.process_time() - start
result = evaluate(model, model.env.envs[0])
record = {"layout": layout, "lr": learning_rate, "cpu_s": cpu, "test_success": result.success_rate,
          "test_arrival": result.arrival_rate, "makespan": result.makespan,
          "last100_success": float(np.mean(model.ep_success_buffer)),
          "last100_reward": float(np.mean([info["r"] for info in model.ep_info_buffer]))}
with open(out, "w") as file:
    json.dump(record, file, indent=1)
print(json.dumps(record, indent=1))
