"""Shared fixtures: the real MovingAI benchmark files bundled with the package."""

from pathlib import Path

import pytest

from sb3_agv.data import movingai_path


@pytest.fixture(scope="session")
def movingai() -> Path:
    """Folder of the bundled MovingAI maps and scenarios (``sb3_agv/data/movingai``)."""
    return movingai_path("empty-8-8").parent
