"""Shared fixtures: paths of the bundled data (the project stands alone: no ../shared)."""

from __future__ import annotations

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "data"


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return DATA


@pytest.fixture(scope="session")
def peer_ros2() -> Path:
    return DATA / "peer" / "hover_robust_ros2.mcap"


@pytest.fixture(scope="session")
def peer_json() -> Path:
    return DATA / "peer" / "takeoff_landing_json.mcap"
