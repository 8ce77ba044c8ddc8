"""Shared test fixtures. Reference data is read from ../shared/data beside the checkout."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]

# how the run ends: at once after Qt was used, leaving no virtual display or child process behind
pytest_plugins = ("session_end",)


def shared_data_dir() -> Path:
    override = os.environ.get("HANDTEACH_SHARED_DATA")
    return Path(override) if override else REPO_ROOT.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    path = shared_data_dir()
    if not path.is_dir():
        pytest.fail(f"reference data not found at {path} (set HANDTEACH_SHARED_DATA)")
    return path


@pytest.fixture(autouse=True)
def _isolated_user_dirs(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Tests never touch the real user's demonstrations or settings."""
    base = tmp_path_factory.mktemp("user")
    monkeypatch.setenv("HANDTEACH_DATA_DIR", str(base / "data"))
    monkeypatch.setenv("HANDTEACH_CONFIG_DIR", str(base / "config"))
