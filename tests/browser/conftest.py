"""Browser tests: Debian's chromium, headless, opening the app's pages (see bench/emulated_headset.py)."""

from __future__ import annotations

import pytest

from handteach.bench.emulated_headset import HeadsetError, find_chromium


@pytest.fixture(scope="session")
def chromium_path() -> str:
    try:
        return find_chromium()
    except HeadsetError as exc:
        pytest.fail(f"{exc}: the browser tests need it (.ci/run installs it)")
