"""Crash windows (issue 14 §3): a crash between any two steps of recover, edit, delete, restore,
purge and rebuild-index leaves a state that the next open of the store makes consistent.

Each operation is first run once to learn its crash points (``sessions.crashpoints``), then rerun
in a fresh data folder once per point with an exception raised there, and (slow tests) with a real
SIGKILL of a child process at a point of each operation.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from reliability_helpers import assert_consistent, unfinished_episode
from test_sessions_helpers import record_episode

from sessions import crashpoints
from sessions.store import EpisodeRecord, EpisodeStore

ROOT = Path(__file__).resolve().parents[1]


class SimulatedCrashError(Exception):
    """Stands for the process dying at a crash point."""


@pytest.fixture
def hook() -> Iterator[list[Callable[[str], None]]]:
    box: list[Callable[[str], None]] = []
    crashpoints.HOOK = lambda name: box[0](name) if box else None
    yield box
    crashpoints.HOOK = None


def crash_at(target: str, seen: list[str]) -> Callable[[str], None]:
    def at(name: str) -> None:
        seen.append(name)
        if name == target:
            raise SimulatedCrashError(name)

    return at


def two_episodes(root: Path) -> tuple[str, str]:
    """A labelled, noted, tagged episode in recordings/ and another one in the trash."""
    with EpisodeStore(root) as store:
        a = record_episode(store, n=6)
        store.label(a.id, "success")
        store.note(a.id, "first try")
        store.tag(a.id, add=("calib-b",))
        b = record_episode(store, n=4, seed=1)
        store.label(b.id, "failed")
        store.delete(b.id)
    return a.id, b.id


def op_recover(root: Path) -> None:
    EpisodeStore(root).close()


def op_edit(root: Path) -> None:
    with EpisodeStore(root) as store:
        store.label(_first(store), "failed")


def op_note(root: Path) -> None:
    with EpisodeStore(root) as store:
        store.note(_first(store), "second try", append=True)


def op_delete(root: Path) -> None:
    with EpisodeStore(root) as store:
        store.delete(_first(store))


def op_restore(root: Path) -> None:
    with EpisodeStore(root) as store:
        store.restore(store.episodes(trashed=True)[0].id)


def op_purge(root: Path) -> None:
    with EpisodeStore(root) as store:
        store.purge()


def op_rebuild(root: Path) -> None:
    with EpisodeStore(root) as store:
        store.rebuild_index()


def _first(store: EpisodeStore) -> str:
    return store.episodes()[0].id


def setup_recover(root: Path) -> None:
    two_episodes(root)
    with EpisodeStore(root) as store:
        unfinished_episode(store, n=7)


OPERATIONS = {
    "recover": (setup_recover, op_recover),
    "edit": (two_episodes, op_edit),
    "note": (two_episodes, op_note),
    "delete": (two_episodes, op_delete),
    "restore": (two_episodes, op_restore),
    "purge": (two_episodes, op_purge),
    "rebuild-index": (two_episodes, op_rebuild),
}
EXPECTED_POINTS = {
    "recover": ["recover:rewritten", "recover:original-kept"],
    "edit": ["edit:sidecar-written"],
    "note": ["edit:sidecar-written"],
    "delete": ["move:sidecar-moved", "move:file-moved"],
    "restore": ["move:sidecar-moved", "move:file-moved"],
    "purge": ["purge:file-removed", "purge:leftovers-removed"],
    "rebuild-index": ["rebuild:index-cleared"],
}


def rows_as_they_are(root: Path) -> dict[str, EpisodeRecord]:
    with EpisodeStore(root, recover=False) as store:
        return {r.id: r for r in store.episodes() + store.episodes(trashed=True)}


def points_of(name: str, tmp_path: Path, hook: list[Callable[[str], None]]) -> list[str]:
    setup, op = OPERATIONS[name]
    root = tmp_path / f"{name}-dry"
    setup(root)
    seen: list[str] = []
    hook[:] = [crash_at("", seen)]
    op(root)
    hook.clear()
    return list(dict.fromkeys(seen))


@pytest.mark.parametrize("name", list(OPERATIONS))
def test_a_crash_between_any_two_steps_is_completed_by_the_next_open(name, tmp_path, hook):
    points = points_of(name, tmp_path, hook)
    assert points == EXPECTED_POINTS[name]  # a new step must get its crash test too
    setup, op = OPERATIONS[name]
    for point in points:
        root = tmp_path / point.replace(":", "-")
        setup(root)
        before = rows_as_they_are(root)
        hook[:] = [crash_at(point, [])]
        with pytest.raises(SimulatedCrashError):
            op(root)
        hook.clear()
        after = {r.id: r for r in assert_consistent(root)}  # the next open ends consistent
        check_outcome(name, point, before, after)


def check_outcome(name: str, point: str, before: dict[str, EpisodeRecord],
                  after: dict[str, EpisodeRecord]) -> None:  # fmt: skip
    """Nothing the operator set is lost; a half-done change is either finished or undone."""
    def edits(r: EpisodeRecord) -> tuple[str, str, list[str]]:
        return r.label, r.notes, r.tags

    kept = [i for i in before if i in after]
    if name == "purge":  # a purge once begun is finished
        assert set(after) == {i for i, r in before.items() if not r.trashed}
    else:
        assert set(after) == set(before)
    first = min((r for r in before.values() if not r.trashed), key=lambda r: r.start_wall_ns)
    for i in kept:
        b, a = before[i], after[i]
        if name == "edit" and i == first.id:  # the sidecar came first: the edit is taken
            assert a.label == "failed" and (a.notes, a.tags) == (b.notes, b.tags)
        elif name == "note" and i == first.id:
            assert a.notes == "first try\nsecond try" and a.label == b.label
        else:
            assert edits(a) == edits(b)
        if name == "recover" and b.status == "recording":
            assert a.status == "recovered" and a.frames == 7
        moved = name in ("delete", "restore") and point == "move:file-moved" and (
            (name == "delete" and i == first.id) or (name == "restore" and b.trashed))
        assert a.trashed == (not b.trashed if moved else b.trashed), (name, point, i)


def test_sigkill_mid_recovery_no_longer_skips_the_episode_for_good(tmp_path, hook):
    """Old code: "truncated original ... already in trash; skipped" on every later open."""
    with EpisodeStore(tmp_path) as store:
        path = unfinished_episode(store, n=5)
    hook[:] = [crash_at("recover:original-kept", [])]
    with pytest.raises(SimulatedCrashError):
        EpisodeStore(tmp_path)
    hook.clear()
    assert (tmp_path / "trash" / f"{path.name}.truncated").exists()
    (row,) = assert_consistent(tmp_path)
    assert row.status == "recovered" and row.frames == 5
    assert len(list((tmp_path / "trash").glob("*.truncated"))) == 1


def test_a_dead_recording_can_be_deleted(tmp_path):
    """Old code refused ("being recorded") for a row whose recorder had died."""
    with EpisodeStore(tmp_path, recover=False) as store:
        path = unfinished_episode(store, n=3)
        assert store.get(path.stem).status == "recording"
        rec = store.delete(path.stem)
    assert rec.trashed and rec.status == "recovered" and rec.frames == 3
    assert_consistent(tmp_path)


KILL_CHILD = textwrap.dedent("""
    import os, signal, sys
    sys.path[:0] = [{root!r}, {tests!r}]
    from sessions import crashpoints
    from test_reliability_crash import OPERATIONS
    crashpoints.HOOK = lambda name: os.kill(os.getpid(), signal.SIGKILL) if name == {point!r} \\
        else None
    OPERATIONS[{name!r}][1](__import__("pathlib").Path({data!r}))
    print("not killed", flush=True)
""")


@pytest.mark.slow
@pytest.mark.parametrize("name, point", [
    ("recover", "recover:original-kept"), ("edit", "edit:sidecar-written"),
    ("delete", "move:sidecar-moved"), ("delete", "move:file-moved"),
    ("purge", "purge:file-removed"), ("rebuild-index", "rebuild:index-cleared"),
])  # fmt: skip
def test_sigkill_at_a_crash_point_is_completed_by_the_next_open(name, point, tmp_path):
    OPERATIONS[name][0](tmp_path)
    before = rows_as_they_are(tmp_path)
    code = KILL_CHILD.format(root=str(ROOT), tests=str(ROOT / "tests"), data=str(tmp_path),
                             name=name, point=point)  # fmt: skip
    child = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=120)  # fmt: skip
    assert child.returncode == -signal.SIGKILL, child.stdout + child.stderr
    after = {r.id: r for r in assert_consistent(tmp_path)}
    check_outcome(name, point, before, after)


KILL_AT_START = textwrap.dedent("""
    import os, signal, sys
    sys.path[:0] = [{root!r}, {tests!r}]
    from sessions.capture import EpisodeCapture
    from sessions.episode import Calibration
    from sessions.recorder import RecorderConfig
    from sessions.store import EpisodeRecord, EpisodeStore

    def opener(path):
        f = open(path, "xb")
        os.kill(os.getpid(), signal.SIGKILL)  # created, nothing written yet

    store = EpisodeStore({data!r})
    EpisodeCapture.open(store, task="pickplace", modality="robot", calibration=Calibration(),
                        t0_ns=0, config=RecorderConfig(min_free_mb=0), opener=opener)
""")


@pytest.mark.slow
def test_sigkill_between_creating_the_file_and_its_first_write_leaves_nothing_stuck(tmp_path):
    """Old code: a 0-byte file, its row ``recording`` forever, ``delete`` refusing."""
    code = KILL_AT_START.format(root=str(ROOT), tests=str(ROOT / "tests"), data=str(tmp_path))
    child = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=120)  # fmt: skip
    assert child.returncode == -signal.SIGKILL, child.stderr
    with EpisodeStore(tmp_path, recover=False) as store:
        (row,) = store.episodes()
        assert row.status == "recording"
        assert not store.file_path(row).exists()  # the name appears only with the header
    with EpisodeStore(tmp_path) as store:
        assert store.last_scan.discarded == [row.id]
    assert assert_consistent(tmp_path) == []


def _process(tmp_path: Path, *argv: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "console.cli", "process", "--data-dir",
                           str(tmp_path), "--out", str(tmp_path / "ds"), *argv],
                          capture_output=True, text=True, env=env, timeout=300)  # fmt: skip


@pytest.mark.slow
def test_process_skips_recovered_episodes_without_samples_with_a_note(tmp_path):
    """Old code: the default selection aborted with "the episode has no samples"."""
    with EpisodeStore(tmp_path) as store:
        unfinished_episode(store, n=0)
    out = _process(tmp_path, "--json")
    assert "has no samples" not in out.stdout + out.stderr
    note = json.loads(out.stderr.splitlines()[0])
    assert note["reason"].startswith("no samples") and len(note["skipped"]) == 1


@pytest.mark.slow
def test_process_unknown_episode_id_is_a_clear_error_not_a_traceback(tmp_path):
    EpisodeStore(tmp_path).close()
    text = _process(tmp_path, "--episodes", "nosuchid")
    assert text.returncode == 2 and "Traceback" not in text.stderr
    assert "no episode with id 'nosuchid'" in text.stderr
    js = _process(tmp_path, "--episodes", "nosuchid", "--json")
    assert js.returncode == 2 and "no episode with id" in json.loads(js.stdout)["error"]
