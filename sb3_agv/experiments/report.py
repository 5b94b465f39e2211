"""The report of a sweep: training metrics with Welch tests, Tables 2 and 3, figures, and a
plain check of the paper's claims.

Everything is computed from the complete runs below a sweep root (interrupted runs are
listed and left out):

* **training metrics** per (layout, learned method), as in section 4: global average reward,
  final reward, episodes to 90% success (:mod:`sb3_agv.experiments.metrics`), each mean and
  sample standard deviation over seeds, with the two-sided Welch t-test p-value against QMIX
  on the same layout. Episodes to 90% is averaged over the seeds that reached it (``reached``
  says how many did); its test counts a seed that never reached it as one episode past the
  budget (a lower bound), so "QMIX never reaches 90%" enters the test too.
* **Table 2** per (layout, learned method or control): the greedy test's success rate and
  the paper's per-AGV arrival, collision (AGVs with at least one blocked action) and
  deadlock (AGVs that did not arrive, 1 - arrival) rates, then our own stuck rate (AGVs off
  goal that stopped moving) and rule-pool interventions per AGV-step (see
  :mod:`sb3_agv.evaluation.harness`), averaged over seeds (each seed's evaluation counts
  once); path length (makespan) mean and standard deviation over the seeds whose test
  succeeded, or N/A; training wall time and A* calls (distance-oracle lookups) during
  training, averaged over seeds (none for the control); executed collisions, which must be
  zero. Old ``eval.json`` files are read in these definitions
  (:func:`sb3_agv.experiments.runs.upgrade_evaluation`); what they did not measure is N/A.
* **Table 3** per (layout, method), learned methods, planners and the control: success rate
  and path length.
* **control comparison** per (layout, learned method): whether it beats the no-learning
  A*-greedy control (:func:`beats`), a check the paper lacks.
* **claims**: each of the paper's claims that these tables can test, with the verdict
  ``supported``, ``not supported`` or ``not tested`` (runs missing or too few seeds) and the
  numbers behind it, plus "A*-QMIX beats the no-learning control" per layout. Significance
  means p < :data:`ALPHA`; "solves" means a success rate of at least :data:`SOLVED`, "fails"
  at most :data:`FAILED`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Callable, Iterable, Optional, Sequence, Union

from rich.console import Console
from rich.markup import escape

from sb3_agv.envs.layouts import LAYOUTS, load_layout
from sb3_agv.experiments.formatting import TextTable, csv_text, format_duration, format_p, format_percent, format_pm
from sb3_agv.experiments.metrics import WINDOW, TrainingMetrics, mean_std, training_metrics, welch_p_value
from sb3_agv.experiments.runs import RunRecord, find_runs, group_runs, load_run
from sb3_agv.methods import ABLATION_METHODS, CONTROL_METHODS, LEARNED_METHODS, METHODS, SEEDED_METHODS, get_method

#: Significance level of the claims check.
ALPHA = 0.05
#: Test success rate from which a method "solves" a layout.
SOLVED = 0.8
#: Test success rate up to which a method "fails" a layout.
FAILED = 0.2
#: On the large and congested layouts, A*-QMIX's path may be this much longer than CBS's
#: and still count as near-optimal (the paper: 19.0 vs 16.0 and 14.0 vs 13.0).
NEAR_OPTIMAL = 1.25
#: The reference method of the Welch tests.
BASELINE = "qmix"
#: Table 3's method order (the paper's six first, then the other ablation arms, then the controls).
TABLE3_METHODS = ("astar-qmix", "qmix", "vdn", "mappo", "cbs", "lacam", "astar-reward", "astar-selection", *CONTROL_METHODS)
#: The control every learned method is compared with.
CONTROL = CONTROL_METHODS[0]
#: The configurations with A*-guided action selection.
GUIDED = tuple(name for name, method in METHODS.items() if method.guided_exploration)
#: Layouts where the paper finds every method succeeds (the others are the hard ones).
EASY_LAYOUTS = ("simple", "complex")

#: The paper's numbers quoted in the claims (section 4, Tables 2 and 3).
PAPER_REWARD_GAIN = {"simple": "+9.9%", "complex": "+34.0%", "large": "+85.5%", "congested": "-33.93 to 28.21"}
PAPER_MILESTONE = {
    "simple": "858 vs 1176 episodes",
    "complex": "786 vs 989 episodes",
    "large": "791 episodes; QMIX never",
    "congested": "819 episodes; QMIX never",
}

# Fields of the evaluation harness's metrics (eval.json): the paper's Table 2 rates, then ours.
_SUCCESS, _ARRIVAL, _COLLISION, _DEADLOCK = "success_rate", "arrival_rate", "collision_rate", "deadlock_rate"
_STUCK, _INTERVENTIONS = "stuck_rate", "intervention_rate"
_PATH_LENGTH, _EXECUTED = "makespan", "executed_collisions"
#: What Table 2's rate columns mean, printed under it.
TABLE2_NOTE = (
    "Success: episodes in which every AGV arrives. Arrival, Collision, Deadlock: the paper's per-AGV rates "
    "(Collision: AGVs whose intended action hit an obstacle or another AGV at least once, so the rule pool replaced "
    "it; none is executed, see Exec. coll.; Deadlock: AGVs that did not arrive, 1 - Arrival). Ours, not the paper's: "
    "Stuck: AGVs off goal that did not move in the last 5 steps (<= Deadlock; the rest wander); Interv./step: "
    "rule-pool interventions per AGV-step. N/A: not measured (runs written before these columns existed)."
)

Key = tuple[str, str]


@dataclass(frozen=True)
class Claim:
    """One of the paper's claims, checked against the runs.

    Attributes:
        layout: the layout it is about, or ``"all"``.
        statement: the claim in plain words, with the paper's numbers.
        verdict: ``"supported"``, ``"not supported"`` or ``"not tested"``.
        evidence: the numbers from these runs that decide it.
    """

    layout: str
    statement: str
    verdict: str
    evidence: str


@dataclass
class Report:
    """A sweep's report; see the module docstring for each part.

    Attributes:
        root: the sweep root.
        records: the complete runs.
        interrupted: folders of runs without a completion marker (left out).
        training: one dict per (layout, learned method), see :func:`training_rows`.
        table2: one dict per (layout, learned method or control), see :func:`table2_rows`.
        table3: one dict per (layout, method), see :func:`table3_rows`.
        control: one dict per (layout, learned method), see :func:`control_rows`.
        claims: the claims check.
    """

    root: Path
    records: list[RunRecord] = field(repr=False)
    interrupted: list[Path]
    training: list[dict]
    table2: list[dict]
    table3: list[dict]
    control: list[dict]
    claims: list[Claim]


def build_report(root: Union[str, PathLike]) -> Report:
    """Load every complete run below ``root`` and compute the report.

    Raises:
        ValueError: ``root`` holds no complete run, or a run file is unreadable (named).
    """
    complete, interrupted = find_runs(root)
    if not complete:
        raise ValueError(f"{root} holds no complete run (run `sb3-agv sweep` first)")
    records = [load_run(folder) for folder in complete]
    groups = group_runs(records)
    training, table2, table3 = training_rows(groups), table2_rows(groups), table3_rows(groups)
    control = control_rows(table2)
    return Report(
        root=Path(root),
        records=records,
        interrupted=interrupted,
        training=training,
        table2=table2,
        table3=table3,
        control=control,
        claims=check_claims(training, table2, table3, control),
    )


def training_rows(groups: dict[Key, list[RunRecord]]) -> list[dict]:
    """Training metrics per (layout, learned method).

    Each row: ``layout``, ``method``, ``label``, ``seeds``, ``episodes``; mean and std of
    ``global_average_reward``, ``final_reward``, ``final_success_rate`` and
    ``episodes_to_90`` (over the ``reached_90`` seeds that reached it; None if none); and
    ``p_global_average_reward``, ``p_final_reward``, ``p_episodes_to_90`` (Welch against
    QMIX on the same layout, the last with not-reached seeds counted as budget + 1; None for
    QMIX itself or when undefined).
    """
    per_run = {key: [training_metrics(r.progress) for r in runs] for key, runs in groups.items() if key[1] in LEARNED_METHODS}
    rows = []
    for (layout, method), metrics in per_run.items():
        baseline = per_run.get((layout, BASELINE)) if method != BASELINE else None
        reached = [m.episodes_to_90 for m in metrics if m.episodes_to_90 is not None]
        row = {
            "layout": layout,
            "method": method,
            "label": get_method(method).label,
            "seeds": len(metrics),
            "episodes": max(m.n_episodes for m in metrics),
            "reached_90": len(reached),
        }
        for name in ("global_average_reward", "final_reward", "final_success_rate"):
            row[f"{name}_mean"], row[f"{name}_std"] = mean_std([getattr(m, name) for m in metrics])
        row["episodes_to_90_mean"], row["episodes_to_90_std"] = mean_std(reached) if reached else (None, None)
        for name in ("global_average_reward", "final_reward"):
            row[f"p_{name}"] = (
                welch_p_value([getattr(m, name) for m in metrics], [getattr(m, name) for m in baseline])
                if baseline
                else None
            )
        row["p_episodes_to_90"] = welch_p_value(_censored(metrics), _censored(baseline)) if baseline else None
        rows.append(row)
    return rows


def _censored(metrics: Sequence[TrainingMetrics]) -> list[float]:
    """Episodes to 90% per seed, a seed that never reached it counted as one episode past its
    budget (a lower bound on when it would have)."""
    return [m.n_episodes + 1 if m.episodes_to_90 is None else m.episodes_to_90 for m in metrics]


def table2_rows(groups: dict[Key, list[RunRecord]]) -> list[dict]:
    """Table 2 per (layout, learned method or control), in registry order.

    Each row: ``layout``, ``method``, ``label``, ``seeds``; ``success_rate``,
    ``arrival_rate``, ``collision_rate``, ``deadlock_rate`` (the paper's), ``stuck_rate`` and
    ``intervention_rate`` (ours), means over seeds, in [0, 1] (None when a run did not
    measure it); ``path_length_mean`` / ``path_length_std`` over the ``solved_seeds`` whose
    test succeeded (None when none did); ``training_time_s`` and ``astar_calls`` (means over
    seeds; None for the control, which is not trained); ``executed_collisions`` (sum over seeds).
    """
    rows = []
    for (layout, method), runs in groups.items():
        if method not in SEEDED_METHODS:
            continue
        row = {"layout": layout, "method": method, "label": get_method(method).label, "seeds": len(runs)}
        for name in (_SUCCESS, _ARRIVAL, _COLLISION, _DEADLOCK, _STUCK, _INTERVENTIONS):
            values = [_eval(r, name, missing_ok=name in (_STUCK, _INTERVENTIONS)) for r in runs]
            row[name] = None if None in values else mean_std(values)[0]
        row.update(_path_length(runs))
        metrics = [training_metrics(r.progress) for r in runs if r.progress is not None]
        row["training_time_s"] = mean_std([m.training_seconds for m in metrics])[0] if metrics else None
        row["astar_calls"] = mean_std([m.oracle_queries for m in metrics])[0] if metrics else None
        row["executed_collisions"] = int(sum(_eval(r, _EXECUTED) for r in runs))
        rows.append(row)
    return rows


def table3_rows(groups: dict[Key, list[RunRecord]]) -> list[dict]:
    """Table 3 per (layout, method), learned, planners and controls, in :data:`TABLE3_METHODS` order.

    Each row: ``layout``, ``method``, ``label``, ``runs``, ``success_rate`` (mean over runs),
    ``path_length_mean`` / ``path_length_std`` / ``solved_seeds`` and ``executed_collisions``
    as in :func:`table2_rows`.
    """
    rows = []
    for layout in LAYOUTS:
        for method in TABLE3_METHODS:
            runs = groups.get((layout, method))
            if not runs:
                continue
            row = {"layout": layout, "method": method, "label": get_method(method).label, "runs": len(runs)}
            row["success_rate"] = mean_std([_eval(r, _SUCCESS) for r in runs])[0]
            row.update(_path_length(runs))
            row["executed_collisions"] = int(sum(_eval(r, _EXECUTED) for r in runs))
            rows.append(row)
    return rows


def _eval(record: RunRecord, name: str, missing_ok: bool = False) -> Optional[float]:
    """A run's metric; None where ``missing_ok`` and the run did not measure it, else a
    missing value is an error naming the file."""
    value = record.evaluation.get(name)
    if value is None:
        if missing_ok:
            return None
        raise ValueError(f"{record.folder}: eval.json has no {name!r}")
    return float(value)


def beats(learned: dict, control: dict) -> bool:
    """Whether a learned method's Table 2 row beats the control's on the same layout: a higher
    test success rate; at equal success, a higher arrival rate; at equal both, a shorter
    path (a method that never succeeded has no path and is not shorter)."""
    for name in (_SUCCESS, _ARRIVAL):
        if not math.isclose(learned[name], control[name], abs_tol=1e-9):
            return learned[name] > control[name]
    ours, theirs = learned["path_length_mean"], control["path_length_mean"]
    return ours is not None and (theirs is None or ours < theirs - 1e-9)


def control_rows(table2: list[dict]) -> list[dict]:
    """Per (layout, learned method) with runs of :data:`CONTROL` on the layout: ``layout``,
    ``method``, ``label``, ``beats_control`` (:func:`beats`), and the success rates and path
    lengths that decide it (``success_rate``, ``control_success_rate``, ``path_length_mean``,
    ``control_path_length_mean``)."""
    t2 = {(r["layout"], r["method"]): r for r in table2}
    rows = []
    for row in table2:
        control = t2.get((row["layout"], CONTROL))
        if row["method"] not in LEARNED_METHODS or control is None:
            continue
        rows.append({
            "layout": row["layout"],
            "method": row["method"],
            "label": row["label"],
            "beats_control": beats(row, control),
            "success_rate": row[_SUCCESS],
            "control_success_rate": control[_SUCCESS],
            "path_length_mean": row["path_length_mean"],
            "control_path_length_mean": control["path_length_mean"],
        })
    return rows


def control_lines(control: Sequence[dict]) -> list[str]:
    """One line per layout: ``learning beats the no-learning control on <layout>: <method> yes/no, ...``."""
    lines = []
    for layout in LAYOUTS:
        rows = [r for r in control if r["layout"] == layout]
        if rows:
            verdicts = ", ".join(f"{r['label']} {'yes' if r['beats_control'] else 'no'}" for r in rows)
            lines.append(f"learning beats the no-learning control on {layout}: {verdicts}")
    return lines


def _path_length(runs: Sequence[RunRecord]) -> dict:
    solved = [float(r.evaluation[_PATH_LENGTH]) for r in runs if _eval(r, _SUCCESS) > 0]
    mean, std = mean_std(solved) if solved else (None, None)
    return {"path_length_mean": mean, "path_length_std": std, "solved_seeds": len(solved)}


# ----------------------------------------------------------------------------- claims
def check_claims(training: list[dict], table2: list[dict], table3: list[dict],
                 control: Sequence[dict] = ()) -> list[Claim]:
    """Check the paper's claims that the tables can test (see the module docstring).

    Per layout present: A*-QMIX's global average reward beats QMIX's; A*-QMIX and A*-Guided
    Selection only reach 90% training success earlier than QMIX; the test success pattern of
    Table 2; guided configurations' paths no longer than QMIX's; their training time below
    QMIX's; the Table 3 pattern (every method solves the easy layouts; on the hard ones only
    A*-QMIX does); A*-QMIX's path length against CBS's; A*-QMIX beats the no-learning control
    (``control``, from :func:`control_rows`; not a claim of the paper, but what makes the
    others mean something). Over all runs: no executed collision.
    """
    train = {(r["layout"], r["method"]): r for r in training}
    t2 = {(r["layout"], r["method"]): r for r in table2}
    t3 = {(r["layout"], r["method"]): r for r in table3}
    layouts = [name for name in LAYOUTS if any(key[0] == name for key in (*train, *t3))]
    claims = []
    for layout in layouts:
        claims.append(_reward_claim(layout, train))
        claims.extend(_milestone_claim(layout, train, method) for method in ("astar-qmix", "astar-selection"))
        claims.append(_test_success_claim(layout, t2))
        claims.append(_path_length_claim(layout, t2))
        claims.append(_training_time_claim(layout, t2))
        claims.append(_table3_claim(layout, t3))
        claims.append(_near_optimal_claim(layout, t3))
        claims.append(_control_claim(layout, t2, control))
    claims.append(_safety_claim(table3))
    return claims


def _not_tested(layout: str, statement: str, missing: Iterable[str]) -> Claim:
    names = ", ".join(get_method(m).label for m in missing)
    return Claim(layout, statement, "not tested", f"no complete runs of {names} on {layout}")


def _verdict(ok: bool) -> str:
    return "supported" if ok else "not supported"


def _p_text(p: Optional[float]) -> str:
    return "p undefined (needs 2+ seeds per method)" if p is None else f"Welch p = {format_p(p)}"


def _reward_claim(layout: str, train: dict) -> Claim:
    statement = (
        f"A*-QMIX has a higher global average reward than QMIX on {layout}, significantly "
        f"(paper: {PAPER_REWARD_GAIN[layout]}, p < 1e-4)"
    )
    missing = [m for m in ("astar-qmix", BASELINE) if (layout, m) not in train]
    if missing:
        return _not_tested(layout, statement, missing)
    a, q = train[(layout, "astar-qmix")], train[(layout, BASELINE)]
    gain = a["global_average_reward_mean"] - q["global_average_reward_mean"]
    relative = f" ({gain / abs(q['global_average_reward_mean']):+.1%})" if q["global_average_reward_mean"] else ""
    p = a["p_global_average_reward"]
    evidence = (
        f"A*-QMIX {format_pm(a['global_average_reward_mean'], a['global_average_reward_std'])} vs QMIX "
        f"{format_pm(q['global_average_reward_mean'], q['global_average_reward_std'])}{relative}, "
        f"{_p_text(p)} over {a['seeds']} vs {q['seeds']} seeds"
    )
    if p is None:
        return Claim(layout, statement, "not tested", evidence)
    return Claim(layout, statement, _verdict(gain > 0 and p < ALPHA), evidence)


def _milestone_claim(layout: str, train: dict, method: str) -> Claim:
    label = get_method(method).label
    paper = f" (paper: {PAPER_MILESTONE[layout]})" if method == "astar-qmix" else ""
    statement = f"{label} reaches 90% training success earlier than QMIX on {layout}{paper}"
    missing = [m for m in (method, BASELINE) if (layout, m) not in train]
    if missing:
        return _not_tested(layout, statement, missing)
    a, q = train[(layout, method)], train[(layout, BASELINE)]
    if min(a["episodes"], q["episodes"]) < WINDOW:
        evidence = f"the runs are shorter ({min(a['episodes'], q['episodes'])} episodes) than the {WINDOW}-episode window"
        return Claim(layout, statement, "not tested", evidence)
    if a["reached_90"] == 0:
        evidence = f"{label} reached 90% in none of {a['seeds']} seeds within {a['episodes']} episodes"
        return Claim(layout, statement, "not supported", evidence)
    p = a["p_episodes_to_90"]
    a_text = f"{label} at episode {format_pm(a['episodes_to_90_mean'], a['episodes_to_90_std'], 0)} ({a['reached_90']}/{a['seeds']} seeds)"
    if q["reached_90"] == 0:
        evidence = f"{a_text}; QMIX never within {q['episodes']} episodes (0/{q['seeds']} seeds), {_p_text(p)}"
        earlier = True
    else:
        q_text = f"QMIX at {format_pm(q['episodes_to_90_mean'], q['episodes_to_90_std'], 0)} ({q['reached_90']}/{q['seeds']} seeds)"
        gap = q["episodes_to_90_mean"] - a["episodes_to_90_mean"]
        earlier = gap > 0
        evidence = (
            f"{label} reaches 90% success {abs(gap):.0f} episodes {'earlier' if earlier else 'later'} than QMIX "
            f"on {layout}: {a_text} vs {q_text}, {_p_text(p)}"
        )
        if a["reached_90"] < a["seeds"] or q["reached_90"] < q["seeds"]:
            evidence += " (the test counts a seed that never reached 90% as budget + 1)"
    if p is None:
        return Claim(layout, statement, "not tested", evidence)
    return Claim(layout, statement, _verdict(a["reached_90"] == a["seeds"] and earlier and p < ALPHA), evidence)


def _test_success_claim(layout: str, t2: dict) -> Claim:
    if layout in EASY_LAYOUTS:
        statement = f"all four ablation configurations pass the greedy test on {layout} in every seed (Table 2: 100%)"
        missing = [m for m in ABLATION_METHODS if (layout, m) not in t2]
        if missing:
            return _not_tested(layout, statement, missing)
        rates = {m: t2[(layout, m)][_SUCCESS] for m in ABLATION_METHODS}
        return Claim(layout, statement, _verdict(all(r == 1.0 for r in rates.values())), _rates_text(rates))
    statement = (
        f"on {layout}, the configurations with A*-guided selection pass the greedy test (success >= {SOLVED:.0%}) "
        f"while QMIX and A*-Distance Reward only fail it (<= {FAILED:.0%}) (Table 2)"
    )
    missing = [m for m in ABLATION_METHODS if (layout, m) not in t2]
    if missing:
        return _not_tested(layout, statement, missing)
    rates = {m: t2[(layout, m)][_SUCCESS] for m in ABLATION_METHODS}
    ok = all(rates[m] >= SOLVED for m in GUIDED) and all(rates[m] <= FAILED for m in ("qmix", "astar-reward"))
    return Claim(layout, statement, _verdict(ok), _rates_text(rates))


def _rates_text(rates: dict) -> str:
    return ", ".join(f"{get_method(m).label} {format_percent(r)}" for m, r in rates.items())


def _path_length_claim(layout: str, t2: dict) -> Claim:
    statement = f"the configurations with A*-guided selection find paths no longer than QMIX's on {layout} (Table 2)"
    missing = [m for m in (*GUIDED, BASELINE) if (layout, m) not in t2]
    if missing:
        return _not_tested(layout, statement, missing)
    lengths = {m: t2[(layout, m)]["path_length_mean"] for m in (*GUIDED, BASELINE)}
    evidence = ", ".join(
        f"{get_method(m).label} {format_pm(t2[(layout, m)]['path_length_mean'], t2[(layout, m)]['path_length_std'])}"
        for m in (*GUIDED, BASELINE)
    )
    if any(lengths[m] is None for m in GUIDED):
        return Claim(layout, statement, "not supported", evidence + " (a guided configuration never succeeded)")
    if lengths[BASELINE] is None:
        return Claim(layout, statement, "supported", evidence + " (QMIX never succeeded)")
    return Claim(layout, statement, _verdict(all(lengths[m] <= lengths[BASELINE] for m in GUIDED)), evidence)


def _training_time_claim(layout: str, t2: dict) -> Claim:
    statement = (
        f"the configurations with A*-guided selection train faster than QMIX on {layout} despite more A* calls "
        "(Table 2; wall time, so machine load matters)"
    )
    missing = [m for m in (*GUIDED, BASELINE) if (layout, m) not in t2]
    if missing:
        return _not_tested(layout, statement, missing)
    times = {m: t2[(layout, m)]["training_time_s"] for m in (*GUIDED, BASELINE)}
    evidence = ", ".join(
        f"{get_method(m).label} {times[m]:.1f} s ({t2[(layout, m)]['astar_calls']:,.0f} A* calls)" for m in times
    )
    return Claim(layout, statement, _verdict(all(times[m] < times[BASELINE] for m in GUIDED)), evidence)


def _table3_claim(layout: str, t3: dict) -> Claim:
    if layout in EASY_LAYOUTS:
        methods = ("astar-qmix", "qmix", "vdn", "mappo", "cbs", "lacam")
        statement = f"every method, learned or search-based, solves {layout} (Table 3: 100%)"
        missing = [m for m in methods if (layout, m) not in t3]
        if missing:
            return _not_tested(layout, statement, missing)
        rates = {m: t3[(layout, m)]["success_rate"] for m in methods}
        return Claim(layout, statement, _verdict(all(r == 1.0 for r in rates.values())), _rates_text(rates))
    others = ("qmix", "vdn", "mappo")
    statement = (
        f"A*-QMIX is the only learned method of the comparison that solves {layout} "
        f"(success >= {SOLVED:.0%}; QMIX, VDN and MAPPO <= {FAILED:.0%}) (Table 3)"
    )
    missing = [m for m in ("astar-qmix", *others) if (layout, m) not in t3]
    if missing:
        return _not_tested(layout, statement, missing)
    rates = {m: t3[(layout, m)]["success_rate"] for m in ("astar-qmix", *others)}
    ok = rates["astar-qmix"] >= SOLVED and all(rates[m] <= FAILED for m in others)
    return Claim(layout, statement, _verdict(ok), _rates_text(rates))


def _near_optimal_claim(layout: str, t3: dict) -> Claim:
    if layout in EASY_LAYOUTS:
        statement = f"A*-QMIX's paths on {layout} are as short as CBS's optimal ones (Table 3, within 0.5 steps)"
        within: Callable[[float, float], bool] = lambda ours, best: ours <= best + 0.5  # noqa: E731
    else:
        statement = f"A*-QMIX's paths on {layout} are near-optimal: at most {NEAR_OPTIMAL - 1:.0%} longer than CBS's (Table 3)"
        within = lambda ours, best: ours <= NEAR_OPTIMAL * best  # noqa: E731
    missing = [m for m in ("astar-qmix", "cbs") if (layout, m) not in t3]
    if missing:
        return _not_tested(layout, statement, missing)
    ours, best = t3[(layout, "astar-qmix")]["path_length_mean"], t3[(layout, "cbs")]["path_length_mean"]
    evidence = f"A*-QMIX {format_pm(ours, t3[(layout, 'astar-qmix')]['path_length_std'])}, CBS {format_pm(best, 0.0)}"
    if best is None:
        return Claim(layout, statement, "not tested", evidence + " (CBS found no plan)")
    if ours is None:
        return Claim(layout, statement, "not supported", evidence + " (A*-QMIX never succeeded)")
    return Claim(layout, statement, _verdict(within(ours, best)), evidence)


def _control_claim(layout: str, t2: dict, control: Sequence[dict]) -> Claim:
    statement = (
        f"A*-QMIX beats the no-learning control ({get_method(CONTROL).label}) on {layout} (higher test success, "
        "then arrival, then a shorter path; not in the paper, which has no such control)"
    )
    missing = [m for m in ("astar-qmix", CONTROL) if (layout, m) not in t2]
    if missing:
        return _not_tested(layout, statement, missing)
    rows = {r["method"]: r for r in control if r["layout"] == layout}
    c = t2[(layout, CONTROL)]
    evidence = (
        f"{control_lines(list(rows.values()))[0]}; control success {format_percent(c[_SUCCESS])}, arrival "
        f"{format_percent(c[_ARRIVAL])}, path {format_pm(c['path_length_mean'], c['path_length_std'])}; A*-QMIX "
        f"{format_percent(rows['astar-qmix']['success_rate'])}, path "
        f"{format_pm(rows['astar-qmix']['path_length_mean'], t2[(layout, 'astar-qmix')]['path_length_std'])}"
    )
    return Claim(layout, statement, _verdict(rows["astar-qmix"]["beats_control"]), evidence)


def _safety_claim(table3: list[dict]) -> Claim:
    statement = "no executed collision (two AGVs in one cell, or a swap) in any greedy test or replayed plan, for any method"
    if not table3:
        return Claim("all", statement, "not tested", "no runs")
    total = sum(row["executed_collisions"] for row in table3)
    runs = sum(row["runs"] for row in table3)
    return Claim("all", statement, _verdict(total == 0), f"{total} executed collisions over {runs} runs")


def training_tables(report: Report) -> list[TextTable]:
    """One display table of training metrics per layout."""
    tables = []
    for layout in LAYOUTS:
        rows = [r for r in report.training if r["layout"] == layout]
        if not rows:
            continue
        body = tuple(
            (
                r["label"],
                str(r["seeds"]),
                format_pm(r["global_average_reward_mean"], r["global_average_reward_std"]),
                format_p(r["p_global_average_reward"]),
                format_pm(r["final_reward_mean"], r["final_reward_std"]),
                format_p(r["p_final_reward"]),
                format_pm(r["episodes_to_90_mean"], r["episodes_to_90_std"], 0) if r["reached_90"] else "not reached",
                f"{r['reached_90']}/{r['seeds']}",
                format_p(r["p_episodes_to_90"]),
                format_percent(r["final_success_rate_mean"]),
            )
            for r in rows
        )
        headers = (
            "Method", "Seeds", "Global avg reward", "p vs QMIX", "Final reward", "p vs QMIX",
            "Episodes to 90%", "Reached", "p vs QMIX", "Final train success",
        )
        title = f"Training metrics, {_layout_title(layout)}, {rows[0]['episodes']} episodes"
        tables.append(TextTable(title, headers, body))
    return tables


def table2_table(report: Report) -> TextTable:
    """Table 2 for display, with :data:`TABLE2_NOTE` saying what each rate means."""
    body = tuple(
        (
            _layout_title(r["layout"]),
            r["label"],
            format_percent(r[_SUCCESS]),
            format_percent(r[_ARRIVAL]),
            format_percent(r[_COLLISION]),
            format_percent(r[_DEADLOCK]),
            format_percent(r[_STUCK]),
            "N/A" if r[_INTERVENTIONS] is None else f"{r[_INTERVENTIONS]:.3f}",
            format_pm(r["path_length_mean"], r["path_length_std"], 1),
            "-" if r["training_time_s"] is None else f"{r['training_time_s']:.1f}",
            "-" if r["astar_calls"] is None else f"{r['astar_calls']:,.0f}",
        )
        for r in report.table2
    )
    headers = ("Environment", "Method", "Success", "Arrival", "Collision", "Deadlock", "Stuck (ours)",
               "Interv./step (ours)", "Path length", "Training time (s)", "A* calls (training)")
    return TextTable("Table 2. MAPF evaluation metrics (greedy test, mean over seeds)", headers, body, TABLE2_NOTE)


def table3_table(report: Report) -> TextTable:
    """Table 3 for display: one row per method, success and path length per layout."""
    layouts = [name for name in LAYOUTS if any(r["layout"] == name for r in report.table3)]
    cells = {(r["layout"], r["method"]): r for r in report.table3}
    body = []
    for method in TABLE3_METHODS:
        if not any((layout, method) in cells for layout in layouts):
            continue
        row = [get_method(method).label]
        for layout in layouts:
            r = cells.get((layout, method))
            row += ["-", "-"] if r is None else [format_percent(r["success_rate"]), format_pm(r["path_length_mean"], r["path_length_std"], 1)]
        body.append(tuple(row))
    headers = ("Method", *(f"{_layout_title(name)} {part}" for name in layouts for part in ("success", "path length")))
    return TextTable("Table 3. Comparison with existing methods", headers, tuple(body))


def control_table(report: Report) -> TextTable:
    """The control comparison for display: per (layout, learned method), success and path of
    the method and of the control, and whether the method beats it."""
    body = tuple(
        (
            _layout_title(r["layout"]),
            r["label"],
            format_percent(r["success_rate"]),
            _length(r["path_length_mean"]),
            format_percent(r["control_success_rate"]),
            _length(r["control_path_length_mean"]),
            "yes" if r["beats_control"] else "no",
        )
        for r in report.control
    )
    label = get_method(CONTROL).label
    headers = ("Environment", "Method", "Success", "Path length", f"{label} success", f"{label} path length", "Beats it")
    note = "Beats it: a higher test success rate; at equal success, a higher arrival rate; at equal both, a shorter path."
    return TextTable("Learned methods against the no-learning control", headers, body, note)


def _length(value: Optional[float]) -> str:
    return "N/A" if value is None else f"{value:.1f}"


def claims_markdown(claims: Sequence[Claim]) -> str:
    """The claims check as a Markdown list, with a count of each verdict first."""
    counts = {v: sum(c.verdict == v for c in claims) for v in ("supported", "not supported", "not tested")}
    lines = [
        "## Which of the paper's claims these runs support",
        "",
        f"{counts['supported']} supported, {counts['not supported']} not supported, {counts['not tested']} not tested "
        f"(significance: p < {ALPHA}).",
        "",
    ]
    for claim in claims:
        lines.append(f"- **{claim.verdict.upper()}** ({claim.layout}): {claim.statement}. {claim.evidence}.")
    return "\n".join(lines) + "\n"


def _layout_title(layout: str) -> str:
    grid, n_agents = load_layout(layout).grid, load_layout(layout).n_agents
    return f"{layout} ({grid.height}x{grid.width}, {n_agents} AGVs)"


# ----------------------------------------------------------------------------- output
def write_report(
    report: Report,
    out: Union[str, PathLike, None] = None,
    *,
    figures: bool = True,
    command: Optional[str] = None,
) -> list[Path]:
    """Write the report's files to ``out`` (default ``<root>/report``).

    Files: ``training_metrics.{md,csv}``, ``table2.{md,csv}``, ``table3.{md,csv}``,
    ``control.{md,csv}`` (when the control ran), ``claims.md``, ``report.md`` (all of it, with
    the figures), and with ``figures=True`` the
    PNG files of :func:`sb3_agv.experiments.figures.write_figures` under ``figures/``.

    Args:
        report: from :func:`build_report`.
        out: output folder (created).
        figures: also draw the figures.
        command: the command line that made the runs, quoted in ``report.md``.

    Returns:
        the paths written.
    """
    out = Path(out) if out is not None else report.root / "report"
    out.mkdir(parents=True, exist_ok=True)
    written = []
    tables = {"training_metrics": training_tables(report), "table2": [table2_table(report)], "table3": [table3_table(report)]}
    data = {"training_metrics": report.training, "table2": report.table2, "table3": report.table3}
    if report.control:
        tables["control"], data["control"] = [control_table(report)], report.control
    for name, parts in tables.items():
        written.append(_write(out / f"{name}.md", "\n".join(t.markdown() for t in parts)))
        written.append(_write(out / f"{name}.csv", csv_text(data[name])))
    claims_text = claims_markdown(report.claims)
    written.append(_write(out / "claims.md", claims_text))
    figure_paths = []
    if figures:
        from sb3_agv.experiments.figures import write_figures

        figure_paths = write_figures(report.records, out / "figures")
    written.append(_write(out / "report.md", _report_markdown(report, tables, claims_text, figure_paths, out, command)))
    return written + figure_paths


def _report_markdown(report, tables, claims_text, figure_paths, out: Path, command: Optional[str]) -> str:
    training = sum(float(r.progress["wall_time"][-1]) for r in report.records if r.progress is not None)
    total = sum(r.seconds or 0.0 for r in report.records)
    lines = [
        "# sb3-agv experiment report",
        "",
        f"Runs: {len(report.records)} complete below `{report.root}`"
        + (f", {len(report.interrupted)} interrupted (left out)" if report.interrupted else "")
        + f". Wall time summed over runs: {format_duration(total)} (H:MM:SS; {format_duration(training)} of it "
        "training); a sweep with W workers takes about that divided by W.",
    ]
    if command:
        lines += ["", f"Made with: `{command}`"]
    lines += ["", claims_text, "## Training metrics", ""]
    lines += [t.markdown() for t in tables["training_metrics"]]
    lines += ["## Table 2", "", tables["table2"][0].markdown(), "## Table 3", "", tables["table3"][0].markdown()]
    if "control" in tables:
        lines += ["## Learned methods against the no-learning control", ""]
        lines += [f"- {line}" for line in control_lines(report.control)]
        lines += ["", tables["control"][0].markdown()]
    if figure_paths:
        lines += ["## Figures", ""]
        lines += [f"![{path.stem}]({path.relative_to(out).as_posix()})" for path in figure_paths]
    return "\n".join(lines) + "\n"


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def print_report(report: Report, console: Optional[Console] = None) -> None:
    """Show the tables and the claims check as rich tables and text."""
    console = console or Console()
    tables = (*training_tables(report), table2_table(report), table3_table(report))
    for table in (*tables, *((control_table(report),) if report.control else ())):
        console.print(table.rich())
    for line in control_lines(report.control):
        console.print(escape(line))
    verdict_style = {"supported": "green", "not supported": "red", "not tested": "yellow"}
    console.print("[bold]Which of the paper's claims these runs support[/bold]")
    for claim in report.claims:
        style = verdict_style[claim.verdict]
        text = escape(f"({claim.layout}): {claim.statement}. {claim.evidence}.")
        console.print(f"[{style}]{claim.verdict.upper()}[/{style}] {text}")
