"""`make demo`: train A*-QMIX briefly on the simple layout, then compare it with a random fleet,
the no-learning A*-greedy control, CBS and LaCAM on the same task, as a rich table and the
greedy fleet's final ANSI frame.

Run: ``python examples/demo.py [--layout simple] [--episodes 600] [--seed 0]``.

The paper trains for 2000 episodes with epsilon falling by 0.5e-3 per episode. To finish in a
couple of minutes the demo decays epsilon 6x faster and learns at 5e-4 with smaller batches;
``examples/train_astar_qmix.py`` runs the paper's settings.
"""

import argparse

import torch
from rich.console import Console

from sb3_agv import QMIX, make_env
from sb3_agv.envs import LAYOUTS
from sb3_agv.evaluation import AStarGreedyPolicy, RandomPolicy, evaluate, results_table
from sb3_agv.planners import CBS, LaCAM

DEMO_SETTINGS = dict(exploration_decay=3e-3, learning_rate=5e-4, batch_size=32, target_update_interval=20)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layout", default="simple", choices=LAYOUTS)
    parser.add_argument("--episodes", type=int, default=600, help="training episodes (default 600)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    console = Console(width=max(Console().width, 170))  # the table needs room when piped

    console.print(f"Training A*-QMIX on the {args.layout} layout for {args.episodes} episodes ...")
    model = QMIX.from_preset("astar-qmix", args.layout, seed=args.seed, device="cpu", **DEMO_SETTINGS)
    model.learn(total_episodes=args.episodes, progress_bar=True)

    env = make_env(args.layout, render_mode="ansi", seed=args.seed)
    results = [
        evaluate(RandomPolicy(seed=args.seed), env, name="random fleet"),
        # What the A*-distances give with no learning: the bar the trained fleet must clear.
        evaluate(AStarGreedyPolicy(env, seed=args.seed), env, name="A*-greedy (no learning)"),
        evaluate(model, env, name=f"A*-QMIX ({args.episodes} episodes)"),
    ]
    frame = env.render()  # the greedy fleet's last frame
    results += [evaluate(CBS(time_limit=30), env, name="CBS"), evaluate(LaCAM(time_limit=30), env, name="LaCAM")]
    console.print(results_table(results, title=f"{args.layout} layout, default task, greedy test episode"))
    console.print(f"A*-QMIX fleet at the end of its test episode (AGV k shown as k, its goal as gk):\n{frame}")


if __name__ == "__main__":
    main()
