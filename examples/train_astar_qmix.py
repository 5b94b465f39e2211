"""Train A*-QMIX with the paper's defaults on one of its layouts, save it, evaluate it.

Run: ``python examples/train_astar_qmix.py [--layout simple] [--episodes 2000] [--seed 0]``.

Table 1 settings (gamma 0.95, epsilon 1.0 - 0.5e-3 per episode, batch 64 episodes, target
update every 100 episodes, eta 0.1) come with the ``"astar-qmix"`` preset; the learning rate
(1e-4, or 1e-5 on the large and congested layouts, section 4.1.3) and the world (AGVs park at
their goals, 100-step episodes: ``PAPER_ENV``) are the ``paper`` sweep plan's. A progress bar shows the
episodes; the model is saved as ``<output>.zip``, loaded back and evaluated greedily
(epsilon 0) through the package's evaluation harness.
"""

import argparse
import time

import torch
from rich.console import Console

from sb3_agv import QMIX
from sb3_agv.envs import LAYOUTS, make_env
from sb3_agv.evaluation import evaluate, results_table
from sb3_agv.experiments.plans import PAPER_ENV, paper_hyperparameters


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layout", default="simple", choices=LAYOUTS)
    parser.add_argument("--episodes", type=int, default=2000, help="training episodes (paper: 2000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-envs", type=int, default=1, help="env copies stepped in lockstep")
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--output", default=None, help="model path (default astar_qmix_<layout>)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--device", default="auto")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    console = Console()
    output = args.output or f"astar_qmix_{args.layout}"

    model = QMIX.from_preset(
        "astar-qmix",
        args.layout,
        env_kwargs=dict(PAPER_ENV),
        seed=args.seed,
        n_envs=args.n_envs,
        **paper_hyperparameters(args.layout, "astar-qmix"),
        device=args.device,
    )
    console.print(f"Training A*-QMIX on the {args.layout} layout ({model.n_agents} AGVs) for {args.episodes} episodes")
    start = time.perf_counter()
    model.learn(total_episodes=args.episodes, progress_bar=True)
    seconds = time.perf_counter() - start
    model.save(output)
    console.print(f"Saved {output}.zip after {seconds:.0f} s ({model.oracle_queries:,} oracle queries)")

    trained = QMIX.load(output)
    env = make_env(args.layout, reward_distance="astar", seed=args.seed, **PAPER_ENV)
    result = evaluate(trained, env, n_episodes=args.eval_episodes, name="A*-QMIX")
    console.print(results_table([result], title=f"A*-QMIX on {args.layout}, greedy, {args.eval_episodes} episodes", vertical=True))
    makespan = "n/a (no successful episode)" if result.makespan is None else f"{result.makespan:.1f}"
    console.print(f"success rate {result.success_rate:.0%}, makespan {makespan}")

if __name__ == "__main__":
    main()
