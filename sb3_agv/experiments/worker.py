"""The process of one run of a local sweep: ``python -m sb3_agv.experiments.worker CONFIG FOLDER``.

``CONFIG`` is the run's ``config.json`` content (a :class:`~sb3_agv.experiments.runs.RunSpec`
as JSON) and ``FOLDER`` the run folder. A fresh interpreter per run keeps runs independent of
each other and of the caller's main module (a script, a notebook, a test runner).
"""

from __future__ import annotations

import argparse
import json
from typing import Optional, Sequence

from sb3_agv.experiments.runs import RunSpec, execute_run


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Do the run; exit status 0 when it completed (an exception exits non-zero with its traceback)."""
    parser = argparse.ArgumentParser(prog="python -m sb3_agv.experiments.worker", description=__doc__)
    parser.add_argument("config", help="the run spec as JSON")
    parser.add_argument("folder", help="the run folder")
    args = parser.parse_args(argv)
    execute_run(RunSpec.from_dict(json.loads(args.config)), args.folder)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
