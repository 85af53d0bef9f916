"""Shared fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def sample_logs() -> Path:
    return REPO / "sample_logs"



#: the reason tests/test_runner_pool.py's ``alone`` fixture gives after re-running a test
#: in a fresh pytest process and asserting that it passed there
RAN_ELSEWHERE = "passed in a fresh process"


def pytest_report_teststatus(report, config):
    """Count a test that ran, and passed, in a fresh process (``alone``) as passed, not as
    skipped: its assertion (the fresh run's exit code) was checked here."""
    if report.when == "setup" and report.skipped and RAN_ELSEWHERE in str(report.longrepr):
        return "passed", ".", "PASSED (in a fresh process)"
    return None
