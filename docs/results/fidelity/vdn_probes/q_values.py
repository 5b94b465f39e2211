"""What a trained VDN (or QMIX) fleet's Q-values say about its failures on simple.

    python docs/results/fidelity/vdn_probes/q_values.py RUN_FOLDER [--episodes 20] [--epsilon 0.2]

RUN_FOLDER is a paper-plan run on simple with its ``model.zip`` (``sb3-agv sweep --preset paper
--layouts simple --methods vdn --seeds 0 --out OUT`` makes ``OUT/simple/vdn/seed_0``). Two
measurements:

1. The greedy test episode: at every step an AGV stands next to its goal, the score of the
   move into the goal against the best other action. For the AGV itself that move is worth
   r4 + r2 = +2 and moving away -1.01, so a fleet that values its own return always enters.
2. Epsilon-greedy episodes: over every driving AGV-step, a least-squares fit of the AGV's
   greedy score on its own discounted return-to-go and on an even share of the team's
   (the team's return-to-go over the AGVs still driving). A sum mixer that splits the team's
   return evenly gives weight to the share, not to the AGV's own return; an AGV that parks
   then gives up its share of its teammates' future, which makes entering the goal look bad.
"""

import argparse
import json
from pathlib import Path

import numpy as np

from sb3_agv import QMIX
from sb3_agv.envs import make_env
from sb3_agv.envs.actions import MOVES
from sb3_agv.envs.warehouse import observation_rows
from sb3_agv.experiments.runs import RunSpec
from sb3_agv.qmix.exploration import epsilon_greedy


def episode(model, env, epsilon: float, rng) -> dict:
    """One episode on the model's Q-values (no guidance); per step the Q-values with the moves
    into shelves or off the map at -inf, positions, driving flags and rewards of every AGV."""
    obs_d, _ = env.reset()
    obs = observation_rows(obs_d, env.possible_agents, env.obs_dim)
    state, record = None, {"scores": [], "positions": [], "driving": [], "rewards": []}
    while env.agents:
        record["positions"].append(np.array(env.positions))
        q_values, available, state = model.controller.scores(obs, state, guided=False)
        scores = np.where(available, q_values, -np.inf)
        record["scores"].append(scores)
        record["driving"].append(obs.any(axis=1))
        obs, rewards, *_ = env.step_arrays(epsilon_greedy(scores, epsilon, rng, available))
        record["rewards"].append(rewards)
    return {key: np.array(value) for key, value in record.items()}


def returns_to_go(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """Discounted return-to-go ``(T, n)`` of per-step rewards ``(T, n)``."""
    out, following = np.zeros_like(rewards), np.zeros(rewards.shape[1])
    for t in range(len(rewards) - 1, -1, -1):
        following = rewards[t] + gamma * following
        out[t] = following
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--epsilon", type=float, default=0.2)
    args = parser.parse_args()
    spec = RunSpec.from_dict(json.loads((args.run / "config.json").read_text()))
    env = make_env(spec.layout, **spec.env_kwargs)
    model = QMIX.load(args.run / "model.zip")

    # 1. the greedy test: next to the goal, is entering it the best-scored action?
    greedy = episode(model, env, 0.0, np.random.default_rng(0))
    goals = np.array(env.goals)  # the layout's fixed task
    beside, entered = 0, 0
    for t, (positions, scores, driving) in enumerate(zip(greedy["positions"], greedy["scores"], greedy["driving"])):
        for agv in np.flatnonzero(driving):
            into = [a for a in range(4) if tuple(positions[agv] + MOVES[a]) == tuple(goals[agv])]
            if not into:
                continue
            beside += 1
            others = np.delete(scores[agv], into[0])
            entered += scores[agv, into[0]] >= others.max()
            if t % 10 == 0 or scores[agv, into[0]] >= others.max():
                print(f"step {t:3d} AGV {agv} at {tuple(positions[agv].tolist())}, goal {tuple(goals[agv].tolist())}: "
                      f"score of entering {scores[agv, into[0]]:.2f}, best other {others.max():.2f}")
    print(f"greedy test: {beside} AGV-steps beside the goal, the move into it scored best in {entered}")

    # 2. own return or an even share of the team's?
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(args.episodes):
        run = episode(model, env, args.epsilon, rng)
        own = returns_to_go(run["rewards"], model.gamma)
        team = own.sum(axis=1)
        for t, driving in enumerate(run["driving"]):
            for agv in np.flatnonzero(driving):
                rows.append((run["scores"][t, agv].max(), own[t, agv], team[t] / driving.sum()))
    score, own, share = np.array(rows).T
    (w_own, w_share, bias), *_ = np.linalg.lstsq(np.stack([own, share, np.ones_like(own)], 1), score, rcond=None)
    print(f"{len(rows)} driving AGV-steps in {args.episodes} episodes at epsilon {args.epsilon}: "
          f"score = {w_own:.2f} x own return + {w_share:.2f} x team return / driving AGVs + {bias:.2f}; "
          f"correlation with own {np.corrcoef(score, own)[0, 1]:.2f}, with the share {np.corrcoef(score, share)[0, 1]:.2f}")


if __name__ == "__main__":
    main()
