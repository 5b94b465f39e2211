"""Train A*-QMIX for lifelong operation, save it, and compare its throughput with PIBT and the control.

Run: ``python examples/train_lifelong.py [--layout congested] [--agents 16] [--episodes 3000]
[--seed 0] [--standoff-patience 1] [--pibt-shield] [--train-through-shield] [--out lifelong_congested]``.

Lifelong (``on_target="restart"``): every AGV that reaches its goal gets a new one from the
env's seeded task stream, and earns the arrival reward again; a training episode runs
``--train-steps`` steps from new random starts. The AGVs see the guided observation (the
A*-distance change of each action) with static A*-distances; the settings are the
``random-tasks`` sweep plan's (learning rate 1e-4, no agent-id input, Table 1 otherwise, so
epsilon reaches its floor 0.05 at episode 1900). SB3's logger writes ``OUT/progress.csv``
(``rollout/deliveries``: goals reached per training episode, means over 10 episodes) and the
model is saved as ``OUT/model.zip``. Then the model, step-by-step PIBT and the A*-greedy
control run ``--test-episodes`` unseen task streams (reset seeds from 1,000,000; a training env
draws from the one stream of its seed) of ``--test-steps`` steps; with ``--standoff-patience K``
the model and the control move an AGV that has stood still off its goal for K steps
(:class:`sb3_agv.evaluation.StandoffBreaker`); with ``--pibt-shield`` PIBT makes their steps
conflict-free instead of the rule pool, each AGV trying its fleet's move first unless it has
stood still off its goal for K steps (default 1; :class:`sb3_agv.evaluation.PIBTShield`), as
``sb3-agv lifelong --pibt-shield`` does. With ``--train-through-shield`` the model also trains
through the shield (``QMIX(..., pibt_shield=True)``: every collected step is made
conflict-free by PIBT, the fleet's chosen moves first), and is tested with it. The table is
printed and written to ``OUT/lifelong.json``; ``sb3-agv lifelong OUT/model.zip ...`` tests the model again, on any
map and fleet size. ``sb3-agv sweep --preset lifelong`` trains and tests the same way over several
seeds and reports throughput against PIBT (``sb3-agv report``).
"""

import argparse
import json
import time
from pathlib import Path

import torch
from rich.console import Console
from stable_baselines3.common.logger import configure

from sb3_agv import QMIX
from sb3_agv.envs import LAYOUTS, make_env
from sb3_agv.evaluation import make_control
from sb3_agv.evaluation.lifelong import evaluate_lifelong, lifelong_table
from sb3_agv.evaluation.pibt_shield import DEFAULT_SHIELD_PATIENCE, with_stuck_agv_help
from sb3_agv.experiments.plans import LIFELONG_ENV, LIFELONG_EPISODES, LIFELONG_TEST_STEPS, random_task_hyperparameters
from sb3_agv.experiments.rollout import UNSEEN_TASK_SEED
from sb3_agv.planners import LifelongPIBT


def lifelong_env(layout: str, n_agents, steps: int, seed=None):
    """The lifelong world this example trains and tests in (the lifelong sweep plan's): random
    starts, a new goal at every arrival, the guided observation."""
    return make_env(layout, **{**LIFELONG_ENV, "max_steps": steps}, n_agents=n_agents, reward_distance="astar", seed=seed)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layout", default="congested", choices=LAYOUTS)
    parser.add_argument("--agents", type=int, default=None, help="fleet size (default: the layout's task size)")
    parser.add_argument("--episodes", type=int, default=LIFELONG_EPISODES,
                        help=f"training episodes (default {LIFELONG_EPISODES})")
    parser.add_argument("--train-steps", type=int, default=LIFELONG_ENV["max_steps"],
                        help=f"steps per training episode (default {LIFELONG_ENV['max_steps']})")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--test-episodes", type=int, default=30, help="unseen task streams to test on (default 30)")
    parser.add_argument("--test-steps", type=int, default=LIFELONG_TEST_STEPS,
                        help=f"steps per test episode (default {LIFELONG_TEST_STEPS})")
    parser.add_argument("--standoff-patience", type=int, default=None, metavar="K",
                        help="test the model and the control with the standoff breaker (default: without); with "
                             "--pibt-shield, the shield's patience (default 1)")
    parser.add_argument("--pibt-shield", action="store_true",
                        help="test the model and the control with PIBT as their collision shield")
    parser.add_argument("--train-through-shield", action="store_true",
                        help="train through the PIBT shield too (its patience: --standoff-patience, default 1); "
                             "implies --pibt-shield")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default lifelong_<layout>)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    args.pibt_shield = args.pibt_shield or args.train_through_shield
    shield = {}
    if args.train_through_shield:
        patience = DEFAULT_SHIELD_PATIENCE if args.standoff_patience is None else args.standoff_patience
        shield = {"pibt_shield": True, "shield_patience": patience}
    console = Console(width=160)
    out = args.out or Path(f"lifelong_{args.layout}")
    out.mkdir(parents=True, exist_ok=True)

    env = lifelong_env(args.layout, args.agents, args.train_steps, seed=args.seed)
    model = QMIX.from_preset("astar-qmix", env, seed=args.seed, device=args.device,
                             **random_task_hyperparameters(args.layout, "astar-qmix"), **shield)
    model.set_logger(configure(str(out), ["csv"]))
    through = " through the PIBT shield" if args.train_through_shield else ""
    console.print(f"Training A*-QMIX lifelong{through} on {args.layout} ({model.n_agents} AGVs) for {args.episodes} episodes")
    start = time.process_time()
    model.learn(total_episodes=args.episodes, log_interval=10, progress_bar=True)
    seconds = time.process_time() - start
    model.save(out / "model.zip")
    console.print(f"{seconds:.0f} s of CPU; saved {out / 'model.zip'}")

    test_env = lifelong_env(args.layout, model.n_agents, args.test_steps)
    fleets = {"A*-QMIX, lifelong": QMIX.load(out / "model.zip").policy_for(test_env),
              "A*-greedy (no learning)": make_control("astar-greedy", test_env, seed=args.seed)}
    helped = {name: with_stuck_agv_help(fleet, test_env.grid, args.seed, args.standoff_patience, args.pibt_shield)
              for name, fleet in fleets.items()}
    fleets = {name + suffix: fleet for name, (fleet, suffix) in helped.items()}
    fleets["PIBT"] = LifelongPIBT(test_env, seed=args.seed)
    results = [evaluate_lifelong(fleet, test_env, n_episodes=args.test_episodes, seed=UNSEEN_TASK_SEED, name=name)
               for name, fleet in fleets.items()]
    console.print(lifelong_table(results))
    (out / "lifelong.json").write_text(json.dumps([result.to_dict() for result in results], indent=2) + "\n")


if __name__ == "__main__":
    main()
