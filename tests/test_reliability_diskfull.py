"""A full disk (issue 14 §2), on a real 3 MiB tmpfs: the recording stops with one clear message,
the row says ``error: disk full``, nothing written before is lost, no partial file is left, and an
episode does not start below the configured free space.

Mounting a tmpfs needs root (or CAP_SYS_ADMIN); without it these tests fail and say why, unless
ARMIMIC_TEST_NO_TMPFS=1 leaves the full disk to the injected-ENOSPC test in
test_sessions_recorder.py (``test_full_disk_stops_recording_with_clear_message...``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from reliability_helpers import assert_consistent
from test_sessions_helpers import PERIOD, T0, make_sample

from hal.types import CameraIntrinsics, RgbdFrame
from sessions import schema
from sessions.capture import EpisodeCapture
from sessions.episode import Calibration
from sessions.errors import DiskFullError
from sessions.mcapfile import has_footer, read_header, read_partial
from sessions.recorder import RecorderConfig, RecordSample
from sessions.store import EpisodeStore

ROOT = Path(__file__).resolve().parents[1]


def _mount(path: Path, size: str) -> None:
    path.mkdir(exist_ok=True)
    tool = shutil.which("mount")
    out = (subprocess.run([tool, "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                          capture_output=True, text=True) if tool else None)  # fmt: skip
    if out is None or out.returncode != 0:
        why = "no mount command" if out is None else out.stderr.strip() or f"exit {out.returncode}"
        msg = (f"cannot mount a {size} tmpfs at {path} ({why}): the disk-full tests need root or "
               "CAP_SYS_ADMIN")  # fmt: skip
        if os.environ.get("ARMIMIC_TEST_NO_TMPFS") == "1":
            pytest.skip(f"{msg}; ARMIMIC_TEST_NO_TMPFS=1 leaves it to the injected ENOSPC test")
        pytest.fail(f"{msg}; set ARMIMIC_TEST_NO_TMPFS=1 to rely on the injected ENOSPC test")


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A data folder on its own 3 MiB tmpfs."""
    mnt = tmp_path / "disk"
    _mount(mnt, "3m")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def noisy_sample(t_ns: int, rng: np.random.Generator) -> RecordSample:
    """A grid sample whose 240x320 colour and depth do not compress (~0.4 MB on disk)."""
    base = make_sample(t_ns)
    color = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    depth = rng.integers(300, 4000, (240, 320), dtype=np.uint16)
    ext = RgbdFrame(color, depth, 0.001, CameraIntrinsics(320, 240, 300, 300, 160, 120), t_ns, "t")
    return dataclasses.replace(base, ext=ext)


def fill_until_full(cap: EpisodeCapture, paced: bool) -> tuple[int, int]:
    """Feed samples until the recorder stops; returns (accepted, last grid time [ns])."""
    rng = np.random.default_rng(0)
    accepted, t = 0, T0
    for i in range(500):
        if not cap.recorder.running:
            break
        t = T0 + i * PERIOD
        accepted += cap.submit(noisy_sample(t, rng))
        if paced:
            time.sleep(0.02)  # a live loop's pace: the writer thread keeps up
    assert not cap.recorder.running, "the 3 MiB disk never filled"
    return accepted, t


def open_capture(store: EpisodeStore, realtime: bool, events: list) -> EpisodeCapture:
    return EpisodeCapture.open(
        store, task="pickplace", modality="robot", calibration=Calibration(), t0_ns=T0,
        config=RecorderConfig(min_free_mb=0, block_when_full=not realtime, chunk_seconds=0.2),
        on_event=lambda kind, data: events.append((kind, data)),
    )  # fmt: skip


def sample_times(path: Path) -> list[int]:
    """Sample log times on the session clock [ns] (the file's are Unix time)."""
    clock = read_header(path).clock
    with open(path, "rb") as f:
        return [clock.to_session(m.log_time) for _, ch, m in make_reader(f).iter_messages()
                if ch.topic == schema.SAMPLE]  # fmt: skip


@pytest.mark.parametrize("realtime", [False, True], ids=["stepped", "realtime"])
def test_disk_full_stops_with_one_clear_message_and_loses_nothing_written(small_disk, realtime):
    events: list = []
    with EpisodeStore(small_disk) as store:
        cap = open_capture(store, realtime, events)
        accepted, t = fill_until_full(cap, paced=realtime)
        with pytest.raises(DiskFullError) as caught:
            cap.stop(t + PERIOD)
        rec = store.get(cap.id)
        path = store.file_path(rec)
    err = caught.value
    assert str(err) == (f"disk full: recording {path} stopped; its {err.samples_kept} samples "
                        f"written before are kept ({err.free_bytes / 2**20:.1f} MB free; free "
                        "some space before recording again)")  # fmt: skip
    assert err.file == path and 0 < err.samples_kept <= accepted
    assert [k for k, _ in events] == ["recorder_error"] and events[0][1]["message"] == str(err)
    assert rec.status == "error" and rec.error.startswith(str(err))
    assert rec.frames == err.samples_kept
    leftovers = [p.name for p in path.parent.iterdir() if p.suffix != ".mcap"]
    assert leftovers == [], leftovers  # no .recovering, no .new
    if has_footer(path):  # the disk had room to finish it right away
        kept = sample_times(path)
    else:  # or the kept chunks wait on disk for the room to finish the file
        header, _, channels, kept_messages = read_partial(path)
        sample_channel = next(c.id for c in channels if c.topic == schema.SAMPLE)
        kept = [header.clock.to_session(m.log_time) for m in kept_messages
                if m.channel_id == sample_channel]  # fmt: skip
    assert kept == [T0 + i * PERIOD for i in range(err.samples_kept)]
    subprocess.run(["mount", "-o", "remount,size=64m", str(small_disk)], check=True)
    (row,) = assert_consistent(small_disk)  # with room again, the next open finishes the file
    assert (row.status, row.frames) == ("error", err.samples_kept)
    assert sample_times(small_disk / row.file) == kept


def test_episode_does_not_start_below_the_minimum_free_space(small_disk):
    with EpisodeStore(small_disk) as store:
        with pytest.raises(DiskFullError, match=r"not starting episode .*MB free on .*below the "
                                                r"minimum of 500 MB"):  # fmt: skip
            EpisodeCapture.open(store, task="pickplace", modality="robot",
                                calibration=Calibration(), t0_ns=T0,
                                config=RecorderConfig(min_free_mb=500))  # fmt: skip
        assert store.episodes() == []
    assert sorted(p.name for p in (small_disk / "recordings").iterdir()) == []


def test_edits_on_a_full_disk_use_the_reserve_then_fail_clearly(small_disk):
    with EpisodeStore(small_disk) as store:
        cap = open_capture(store, realtime=False, events=[])
        cap.submit(make_sample(T0))
        rec = cap.stop(T0 + PERIOD)
        assert (small_disk / ".reserve").exists()
        filler = small_disk / "filler"
        with open(filler, "wb", buffering=0) as f, pytest.raises(OSError):
            while True:
                f.write(os.urandom(2**16))
        notes = 0
        full = r"(No space left on device|database or disk is full)"
        message = rf"^disk full: cannot write \S+(sqlite|json): .*{full} \(\d+\.\d MB free\)$"
        with pytest.raises(DiskFullError, match=message):
            for notes in range(1, 400):  # the reserve first gives room, then none is left
                store.note(rec.id, f"{notes} " + "x" * 2000, append=True)
        assert not (small_disk / ".reserve").exists() and notes > 1
        filler.unlink()
    (row,) = assert_consistent(small_disk)  # sidecar and row agree: the failed edit or none
    assert row.notes.count("x" * 2000) in (notes - 1, notes)


@pytest.mark.slow
@pytest.mark.parametrize("free_mb, expect", [
    ("0", "disk full: recording "), ("500", "disk full: not starting episode "),
])  # fmt: skip
def test_armimic_record_stepped_ends_with_one_clear_line_on_a_full_disk(small_disk, free_mb,
                                                                         expect):  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT), "ARMIMIC_MIN_FREE_MB": free_mb}
    out = subprocess.run([sys.executable, "-m", "console.cli", "record", "--no-ego",
                          "--data-dir", str(small_disk)],
                         capture_output=True, text=True, env=env, timeout=600)  # fmt: skip
    assert out.returncode == 2 and "Traceback" not in out.stderr, out.stderr
    (line,) = [ln for ln in out.stderr.splitlines() if "error" in ln]
    assert line.startswith(f"armimic record: error: {expect}")
    subprocess.run(["mount", "-o", "remount,size=64m", str(small_disk)], check=True)
    rows = assert_consistent(small_disk)
    assert [r.status for r in rows] == (["error"] if free_mb == "0" else [])
    assert all(r.frames > 0 and r.error.startswith("disk full: recording") for r in rows)
    for r in rows:  # make room again; then the same under --json: one JSON error
        (small_disk / r.file).unlink()
    subprocess.run(["mount", "-o", "remount,size=3m", str(small_disk)], check=True)
    js = subprocess.run([sys.executable, "-m", "console.cli", "record", "--no-ego", "--json",
                         "--data-dir", str(small_disk)],
                        capture_output=True, text=True, env=env, timeout=600)  # fmt: skip
    assert js.returncode == 2 and "Traceback" not in js.stderr, js.stderr
    assert json.loads(js.stdout.splitlines()[-1])["error"].startswith(expect)
