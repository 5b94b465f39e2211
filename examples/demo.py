"""`make demo`: a random fleet on the congested layout, shown as a rich table and an ANSI frame.

Run: ``python examples/demo.py [--layout congested] [--seed 0]``.
"""

import argparse

import numpy as np
from rich.console import Console
from rich.table import Table

from sb3_agv import make_env
from sb3_agv.envs import LAYOUTS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layout", default="congested", choices=LAYOUTS)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    console = Console()
    env = make_env(args.layout, seed=args.seed, render_mode="ansi")
    env.reset(seed=args.seed)
    rng = np.random.default_rng(args.seed)
    team_reward, interventions = 0.0, 0
    while env.agents:
        _, rewards, _, _, infos = env.step({agent: int(rng.integers(5)) for agent in env.agents})
        team_reward += sum(rewards.values())
        interventions += sum(info["intervened"] for info in infos.values())
    summary = infos["agv_0"]
    table = Table(title=f"Random fleet on the {args.layout} layout ({env.n_agents} AGVs)")
    for column in ("steps", "arrived", "success", "team reward", "rule-pool interventions"):
        table.add_column(column, justify="right")
    table.add_row(
        str(summary["length"]),
        f"{summary['arrivals']}/{env.n_agents}",
        str(summary["success"]),
        f"{team_reward:.2f}",
        str(interventions),
    )
    console.print(table)
    console.print(f"Final frame (AGV k shown as k, its goal as gk):\n{env.render()}")


if __name__ == "__main__":
    main()
