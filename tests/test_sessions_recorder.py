"""Recorder: foxglove schemas, crash safety (SIGKILL → recovered), write errors, bounded queue."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from test_sessions_helpers import PERIOD, T0, make_sample, mcap_files, record_episode

from sessions import schema
from sessions.capture import EpisodeCapture
from sessions.episode import Calibration
from sessions.errors import DiskFullError
from sessions.mcapfile import has_footer, read_header
from sessions.recorder import RecorderConfig
from sessions.store import EpisodeStore

ROOT = Path(__file__).resolve().parents[1]


def test_file_opens_with_mcap_reader_and_shows_foxglove_schemas(tmp_path):
    with EpisodeStore(tmp_path) as store:
        rec = record_episode(store, n=5)
    with open(tmp_path / rec.file, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        names = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        meta = {m.name for m in reader.iter_metadata()}
    assert names["/ext/color"] == names["/ego/color"] == "foxglove.CompressedImage"
    assert names["/ext/depth"] == "foxglove.CompressedImage"  # 16-bit PNG
    assert names["/ext/calibration"] == "foxglove.CameraCalibration"
    assert {names[t] for t in ("/tf/head", "/tf/wrist", "/tf/tcp", "/tf/base")} == {
        "foxglove.FrameTransform"}
    assert names["/robot/joint_state"] == "armimic.JointState"
    assert names["/armimic/sample"] == "armimic.Sample"
    assert meta == {schema.META_EPISODE, schema.META_CALIBRATION, schema.META_SUMMARY}
    counts = summary.statistics.channel_message_counts
    sample_channel = next(c.id for c in summary.channels.values() if c.topic == schema.SAMPLE)
    assert counts[sample_channel] == 5


CHILD = textwrap.dedent("""
    import sys, time
    sys.path[:0] = [{root!r}, {tests!r}]
    from test_sessions_helpers import make_sample, K, PERIOD, T0
    from sessions.capture import EpisodeCapture
    from sessions.episode import Calibration
    from sessions.store import EpisodeStore
    store = EpisodeStore({data!r})
    cap = EpisodeCapture.open(store, task="pickplace", modality="robot",
                              calibration=Calibration(intrinsics=K), t0_ns=T0)
    i = 0
    while True:
        t = T0 + i * PERIOD
        cap.submit(make_sample(t, size=(240, 320)))
        print(i + 1, t, flush=True)
        i += 1
        time.sleep(0.1)
""")


def test_sigkill_mid_episode_is_recovered_with_at_most_1s_lost(tmp_path):
    code = CHILD.format(root=str(ROOT), tests=str(ROOT / "tests"), data=str(tmp_path))
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    submitted, last_t = 0, 0
    assert child.stdout is not None
    for line in child.stdout:
        submitted, last_t = (int(v) for v in line.split())
        if submitted >= 25:
            break
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    (path,) = mcap_files(tmp_path)
    assert not has_footer(path)
    with EpisodeStore(tmp_path) as store:
        assert store.last_scan.recovered == [path.stem]
        rec = store.get(path.stem)
    assert rec.status == "recovered"
    assert has_footer(path) and read_header(path).summary.status == "recovered"
    assert rec.frames >= submitted - 10  # 10 Hz: at most 1 s of samples missing
    last_kept = T0 + (rec.frames - 1) * PERIOD
    assert last_t - last_kept <= 1_000_000_000
    assert (tmp_path / "trash" / f"{path.name}.truncated").exists()  # original kept until purge


class FailingFile:
    """A file that raises ENOSPC once ``limit`` bytes have been written (a full disk)."""

    def __init__(self, path: Path, limit: int) -> None:
        self._f = open(path, "xb")  # noqa: SIM115
        self._limit = limit

    def write(self, data: bytes) -> int:
        if self._f.tell() + len(data) > self._limit:
            raise OSError(errno.ENOSPC, "No space left on device")
        return self._f.write(data)

    def __getattr__(self, name: str):
        return getattr(self._f, name)


def test_full_disk_stops_recording_with_clear_message_and_keeps_what_was_written(tmp_path):
    events = []
    with EpisodeStore(tmp_path) as store:
        cap = EpisodeCapture.open(
            store, task="stack", modality="robot", calibration=Calibration(), t0_ns=T0,
            config=RecorderConfig(chunk_seconds=0.2, fsync=False, block_when_full=True),
            on_event=lambda kind, data: events.append((kind, data)),
            opener=lambda p: FailingFile(p, 20_000),
        )  # fmt: skip
        accepted = 0
        for i in range(200):
            if cap.submit(make_sample(T0 + i * PERIOD)):
                accepted += 1
        with pytest.raises(DiskFullError) as caught:
            cap.stop(T0 + 200 * PERIOD)
        rec = store.get(cap.id)
    err = caught.value
    assert err is cap.recorder.error and str(err).startswith("disk full: ")
    assert cap.id in str(err) and f"its {err.samples_kept} samples written before are kept" in str(
        err) and "MB free" in str(err)
    assert events and events[0][0] == "recorder_error"
    assert accepted < 200  # it stopped accepting after the error
    assert rec.status == "error" and rec.error.startswith("disk full: ")
    assert 0 < rec.frames == err.samples_kept <= accepted  # the row counts what the file holds
    assert not list((tmp_path / "recordings").glob("*.recovering"))


class SlowFile:
    def __init__(self, path: Path, gate: threading.Event) -> None:
        self._f = open(path, "xb")  # noqa: SIM115
        self._gate = gate

    def write(self, data: bytes) -> int:
        self._gate.wait()
        return self._f.write(data)

    def __getattr__(self, name: str):
        return getattr(self._f, name)


def test_writer_falling_behind_drops_and_counts_never_blocks(tmp_path):
    gate = threading.Event()
    gate.set()
    with EpisodeStore(tmp_path) as store:
        cap = EpisodeCapture.open(
            store, task="pickplace", modality="hand", calibration=Calibration(), t0_ns=T0,
            config=RecorderConfig(max_pending=4, fsync=False),
            opener=lambda p: SlowFile(p, gate),
        )  # fmt: skip
        gate.clear()  # the disk stalls: the writer thread blocks in write()
        results = [cap.submit(make_sample(T0 + i * PERIOD)) for i in range(50)]
        gate.set()
        rec = cap.stop(T0 + 50 * PERIOD)
    assert results.count(False) == cap.recorder.drops > 0
    assert rec.drops == cap.recorder.drops
    assert rec.frames == results.count(True)
    assert rec.status == "ok"


def test_bad_sample_is_rejected_naming_the_field_and_recording_goes_on(tmp_path):
    with EpisodeStore(tmp_path) as store:
        cap = EpisodeCapture.open(store, task="pickplace", modality="robot",
                                  calibration=Calibration(), t0_ns=T0,
                                  config=RecorderConfig(fsync=False, block_when_full=True))
        cap.submit(make_sample(T0))
        bad = make_sample(T0 + PERIOD)
        bad.poses["head"] = type(bad.poses["head"])(T0 + PERIOD, np.full((4, 4), np.nan))
        with pytest.raises(ValueError, match=r"poses\['head'\]: must be a finite 4x4"):
            cap.submit(bad)
        bad.poses["elbow"] = bad.poses.pop("head")
        with pytest.raises(ValueError, match="unknown pose 'elbow'"):
            cap.submit(bad)
        cap.submit(make_sample(T0 + 2 * PERIOD))
        rec = cap.stop(T0 + 3 * PERIOD)
    assert rec.status == "ok" and rec.frames == 2


def test_writer_error_keeps_the_chunk_in_progress(tmp_path):
    with EpisodeStore(tmp_path) as store:
        cap = EpisodeCapture.open(store, task="pickplace", modality="robot",
                                  calibration=Calibration(), t0_ns=T0,
                                  config=RecorderConfig(fsync=False, block_when_full=True))
        cap.submit(make_sample(T0))
        cap.recorder.event(schema.EVENTS, T0, {"kind": "x", "data": {"bad": float("nan")}})
        rec = cap.stop(T0 + PERIOD)
    assert "Out of range float values" in rec.error
    assert rec.status == "error" and rec.frames == 1


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="max_pending"):
        RecorderConfig(max_pending=0)
    with pytest.raises(ValueError, match="chunk_seconds"):
        RecorderConfig(chunk_seconds=10)
