"""Shared fixtures: paths to the real KITTI data in ../shared/data (never copied here)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared test data not found at {SHARED_DATA}")
    return SHARED_DATA


@pytest.fixture(scope="session")
def kitti00_gt(shared_data) -> Path:
    return shared_data / "kitti_gt" / "00.txt"


@pytest.fixture(scope="session")
def kitti06_snippet(shared_data) -> Path:
    return shared_data / "kitti06_snippet"
