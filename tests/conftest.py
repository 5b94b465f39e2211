"""Shared fixtures: the real MovingAI benchmark files bundled with the package, and a folder
for the loggers that SB3 configures itself."""

from pathlib import Path

import pytest

from sb3_agv.data import movingai_path


@pytest.fixture(autouse=True, scope="session")
def sb3_log_folder(tmp_path_factory):
    """Point ``SB3_LOGDIR`` into pytest's temporary folder for the whole run.

    A ``learn`` without a logger of its own makes SB3 create a dated folder under the system's
    temporary directory (``SB3-<date>``), one per call; without this the suite would leave
    dozens there on every run.
    """
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("SB3_LOGDIR", str(tmp_path_factory.mktemp("sb3_logs")))
        yield


@pytest.fixture(scope="session")
def movingai() -> Path:
    """Folder of the bundled MovingAI maps and scenarios (``sb3_agv/data/movingai``)."""
    return movingai_path("empty-8-8").parent
