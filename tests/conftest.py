"""Shared fixtures: paths to the real MovingAI benchmark files beside the repository."""

from pathlib import Path

import pytest

MOVINGAI = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "movingai"


@pytest.fixture(scope="session")
def movingai() -> Path:
    """Folder of the MovingAI maps and scenarios (``<repo>/../shared/data/movingai``)."""
    if not MOVINGAI.is_dir():
        pytest.fail(f"MovingAI benchmark files not found at {MOVINGAI}")
    return MOVINGAI
