"""Shared test fixtures. Reference data is read from ../shared/data beside the checkout."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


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


_exit_status = 0


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    global _exit_status
    _exit_status = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    """After the summary, end the process at once when Qt was used: tearing PySide6 down (closed
    windows with GL views, Qt's GL context, widgets whose wrappers the interpreter frees last) can
    crash at interpreter exit after every test has passed, which would turn a green run red."""
    import sys

    if "PySide6.QtWidgets" in sys.modules:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_exit_status)
