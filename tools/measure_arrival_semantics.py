"""Which arrival semantics and episode limit do the paper's training numbers imply?

The paper reports a window-100 training success of 90% at episode 858 for its guided arms on
the simple layout, when epsilon is 1 - 858 * 0.5e-3 = 0.57 (QMIX: episode 1176, epsilon 0.41),
and similar milestones near epsilon 0.6 on large and congested. No learner does better at an
exploration rate than a fleet that is perfect whenever it does not explore, so this script
measures that bound: the A*-greedy control with probability epsilon of a random feasible move
(`AStarGreedyPolicy(epsilon=...)`), under each arrival semantics and episode limit, on the
paper tasks. Its table is docs/paper_fidelity.md's.

    python tools/measure_arrival_semantics.py [--episodes 40] [--layouts simple complex large]
"""

from __future__ import annotations

import argparse

from sb3_agv import make_env
from sb3_agv.evaluation import AStarGreedyPolicy, evaluate

EPSILONS = (0.41, 0.57)
SETTINGS = (("nothing", None), ("stay", None), ("nothing", 100), ("stay", 100), ("stay", 200))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=40, help="episodes per cell (default 40)")
    parser.add_argument("--layouts", nargs="+", default=["simple", "complex", "large"], help="paper layouts")
    args = parser.parse_args()
    header = " | ".join(f"success at eps {eps}" for eps in EPSILONS)
    print(f"| layout | on_target | max_steps | {header} |")
    print("| --- | --- | --- |" + " --- |" * len(EPSILONS))
    for layout in args.layouts:
        for on_target, max_steps in SETTINGS:
            env = make_env(layout, on_target=on_target, max_steps=max_steps)
            cells = []
            for epsilon in EPSILONS:
                fleet = AStarGreedyPolicy(env, seed=1, epsilon=epsilon)
                cells.append(f"{evaluate(fleet, env, n_episodes=args.episodes, seed=0).success_rate:.0%}")
            limit = "default" if max_steps is None else str(max_steps)
            env.reset()
            print(f"| {layout} | {on_target} | {limit} ({env.max_steps}) | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
