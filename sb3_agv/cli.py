"""The ``sb3-agv`` command. Each package that offers subcommands has a ``cli`` module with a
``register(subparsers)`` function; this file only gathers them."""

from __future__ import annotations

import argparse
from importlib import import_module
from typing import Optional, Sequence

from sb3_agv.methods import CONTROL_METHODS, LEARNED_METHODS, METHODS, PLANNER_METHODS, STEP_PLANNER_METHODS

#: Modules whose ``register(subparsers)`` adds subcommands, in help order.
COMMAND_MODULES: list[str] = ["sb3_agv.experiments.cli", "sb3_agv.evaluation.cli"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every registered subcommand; its help lists the methods by kind."""
    groups = (("learned", LEARNED_METHODS), ("planners", PLANNER_METHODS), ("no-learning control", CONTROL_METHODS),
              ("step planner, for lifelong operation", STEP_PLANNER_METHODS))
    methods = "; ".join(f"{kind}: " + ", ".join(f"{name} ({METHODS[name].label})" for name in names) for kind, names in groups)
    parser = argparse.ArgumentParser(prog="sb3-agv", description="Multi-AGV path planning in warehouses.",
                                     epilog=f"methods: {methods}")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for module in COMMAND_MODULES:
        import_module(module).register(subparsers)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``sb3-agv`` with ``argv`` (default: the process's arguments); returns the exit status."""
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
