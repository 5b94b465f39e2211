"""Train the MAPPO baseline on a paper layout within the paper's budget, save it, reload it and
evaluate it greedily with the shared evaluation harness.

The budget is that of the ``"mappo"`` settings (``MAPPO_SETTINGS``): 2000 episodes' worth of env steps (2000 times the
layout's episode limit) in the paper plan's world (``PAPER_ENV``: AGVs park at their goals, 100-step
episodes). The reward distance defaults to Manhattan, as for the paper's plain
QMIX, VDN and MAPPO baselines (the A*-distance reward is part of A*-QMIX).

Run: ``python examples/train_mappo.py [--layout simple] [--seed 0] [--critic central]
[--episodes 2000] [--reward-distance manhattan] [--out mappo_simple.zip]``
(about 1.5 minutes on one CPU core for the simple layout).
"""

import argparse
import dataclasses
import time

import torch
from rich.console import Console

from sb3_agv import MAPPO, make_env
from sb3_agv.envs import LAYOUTS
from sb3_agv.evaluation import evaluate, results_table
from sb3_agv.experiments.plans import PAPER_ENV
from sb3_agv.mappo import MAPPO_SETTINGS, PAPER_EPISODES


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layout", default="simple", choices=LAYOUTS)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--critic", default="central", choices=("central", "local"), help="central: MAPPO, local: IPPO")
    parser.add_argument("--episodes", type=int, default=PAPER_EPISODES, help="budget in episodes' worth of env steps")
    parser.add_argument("--reward-distance", default="manhattan", choices=("manhattan", "astar"))
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--out", default=None, help="model file (default: mappo_<layout>.zip)")
    args = parser.parse_args()
    torch.set_num_threads(1)

    env = make_env(args.layout, reward_distance=args.reward_distance, seed=args.seed, **PAPER_ENV)  # AGVs park, 100 steps
    settings = dataclasses.replace(MAPPO_SETTINGS["mappo" if args.critic == "central" else "ippo"], episodes=args.episodes)
    budget = settings.total_timesteps(env)
    model = settings.make_model(env, seed=args.seed, device="cpu")
    print(f"Training {settings.name} on {args.layout} ({env.n_agents} AGVs) for {budget} env steps ...")
    start = time.perf_counter()
    model.learn(total_timesteps=budget, progress_bar=True)
    solved = list(model.ep_success_buffer)  # one entry per AGV episode, equal within a fleet episode
    print(f"trained in {time.perf_counter() - start:.0f} s; recent training episodes solved: {sum(solved) / max(len(solved), 1):.0%}")

    path = args.out or f"mappo_{args.layout}.zip"
    model.save(path)
    model = MAPPO.load(path, env=env)
    eval_env = make_env(args.layout, reward_distance=args.reward_distance, **PAPER_ENV)
    result = evaluate(model, eval_env, n_episodes=args.eval_episodes, seed=args.seed, name=settings.name.upper())
    Console().print(results_table([result], title=f"Greedy evaluation on {args.layout} (model saved to {path})", vertical=True))


if __name__ == "__main__":
    main()
