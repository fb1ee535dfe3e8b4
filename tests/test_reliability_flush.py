"""Crash-loss bound (issue 14 §4): a chunk reaches the disk once its oldest message is
``chunk_seconds`` old even when no further sample arrives, so a recorder that goes quiet (paused,
waiting, or about to be killed) has everything it accepted on disk."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from polling import wait_until
from test_sessions_helpers import PERIOD, T0, make_sample

from sessions import schema
from sessions.capture import EpisodeCapture
from sessions.episode import Calibration
from sessions.mcapfile import read_partial
from sessions.recorder import RecorderConfig
from sessions.store import EpisodeStore

ROOT = Path(__file__).resolve().parents[1]


def samples_on_disk(path: Path) -> int:
    _, _, channels, messages = read_partial(path)
    ids = {c.id for c in channels if c.topic == schema.SAMPLE}
    return sum(m.channel_id in ids for m in messages)


def test_a_quiet_recorder_flushes_its_chunk_on_time(tmp_path):
    with EpisodeStore(tmp_path) as store:
        cap = EpisodeCapture.open(store, task="pickplace", modality="robot",
                                  calibration=Calibration(), t0_ns=T0,
                                  config=RecorderConfig(chunk_seconds=0.2, fsync=False))
        for i in range(3):  # 0.2 s of recording time: not due by recording time alone
            assert cap.submit(make_sample(T0 + i * PERIOD // 2))
        path = cap.recorder.path
        # no further write: only the writer thread's own clock can close the chunk
        assert wait_until(lambda: samples_on_disk(path) == 3)
        rec = cap.stop(T0 + 2 * PERIOD)
    assert rec.status == "ok" and rec.frames == 3


QUIET_CHILD = textwrap.dedent("""
    import sys, time
    sys.path[:0] = [{root!r}, {tests!r}]
    from test_sessions_helpers import make_sample, PERIOD, T0
    from sessions.capture import EpisodeCapture
    from sessions.episode import Calibration
    from sessions.recorder import RecorderConfig
    from sessions.store import EpisodeStore
    store = EpisodeStore({data!r})
    cap = EpisodeCapture.open(store, task="pickplace", modality="robot",
                              calibration=Calibration(), t0_ns=T0,
                              config=RecorderConfig(chunk_seconds=0.3))
    for i in range(4):
        cap.submit(make_sample(T0 + i * PERIOD // 4))
    print(cap.recorder.path, flush=True)
    time.sleep(600)  # quiet from here on (an operator pausing, a stalled loop), then killed
""")


@pytest.mark.slow
def test_sigkill_of_a_quiet_recorder_loses_nothing_it_accepted(tmp_path):
    """Old code: the last chunk stayed in memory until the next write, and the kill lost it."""
    code = QUIET_CHILD.format(root=str(ROOT), tests=str(ROOT / "tests"), data=str(tmp_path))
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None
        path = Path(child.stdout.readline().strip())
        assert wait_until(lambda: samples_on_disk(path) == 4, attempts=3000)
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait()
    with EpisodeStore(tmp_path) as store:
        (rec,) = store.episodes()
    assert rec.status == "recovered" and rec.frames == 4


@pytest.mark.slow
def test_the_crash_campaign_runs_and_finds_the_store_consistent(tmp_path):
    """A two-kill run of bench/crash_campaign.py (``armimic bench crash-campaign``): every kill
    recovered, nothing stuck or unreadable, the loss measured per kill."""
    import json

    hal = tmp_path / "small.toml"
    hal.write_text("[hal.world]\nwidth = 160\nheight = 120\n")
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "crash_campaign.py"), "--kills",
                          "2", "--hogs", "0", "--max-delay", "0.5", "--hal", str(hal),
                          "--data-dir", str(tmp_path / "campaign"), "--json"],
                         capture_output=True, text=True, timeout=600,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})  # fmt: skip
    result = json.loads(out.stdout.splitlines()[-1])
    assert result["kills"] >= 1 and result["rows"] >= result["kills"], result
    assert result["stuck"] == result["unreadable"] == result["inconsistent"] == [], result
    assert result["unindexed"] == result["episodes_missing"] == [], result
    assert result["loss"]["max_s"] >= 0.0 and out.returncode == 0
