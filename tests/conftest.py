"""Suite-wide rules.

Real-backend tests (markers ``realsense``, ``ur``, ``browser``) must never skip silently: a skip
there means CI did not test the hardware path, so it is turned into a failure that says why.
Set ARMIMIC_ALLOW_HARDWARE_SKIPS=1 to allow it on a developer machine without those SDKs.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

HARDWARE_MARKERS = ("realsense", "ur", "browser")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]):  # type: ignore[no-untyped-def]
    outcome = yield
    report = outcome.get_result()
    if os.environ.get("ARMIMIC_ALLOW_HARDWARE_SKIPS") == "1" or not report.skipped:
        return
    marker = next((m for m in HARDWARE_MARKERS if item.get_closest_marker(m)), None)
    if marker is not None:
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = "failed"
        report.longrepr = (
            f"real-backend test ({marker}) could not run and must not be skipped: {reason}\n"
            "run `bash .ci/dev setup` to install the system packages it needs"
        )


@pytest.fixture
def data_dir(tmp_path, monkeypatch):  # type: ignore[no-untyped-def]
    """An isolated data folder ($ARMIMIC_DATA_DIR) for one test."""
    root = tmp_path / "armimic-data"
    monkeypatch.setenv("ARMIMIC_DATA_DIR", str(root))
    return root


@pytest.fixture(autouse=True)
def _normal_scheduling() -> Iterator[None]:
    """Each test leaves the process on the normal scheduler. A test that leaves it real-time
    (SCHED_FIFO: seen once in a full run, origin unknown) fails here by name, and is undone:
    every later child would inherit it, and a real-time headless Chromium spinning on both
    cores starved the machine (load 100+) until the run was killed."""
    yield
    policy = os.sched_getscheduler(0)
    if policy != os.SCHED_OTHER:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        pytest.fail(f"the test left the process on scheduler policy {policy} (real-time); "
                    "reset to SCHED_OTHER")
