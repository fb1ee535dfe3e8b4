"""Episode store: index rows match files, edits, trash/restore/purge, rebuild, bad input."""

from __future__ import annotations

import json
import sqlite3

import pytest
from test_sessions_align import record_late_and_missed
from test_sessions_helpers import mcap_files, record_episode

from sessions import paths
from sessions.errors import EpisodeNotFoundError, InvalidValueError
from sessions.store import EpisodeStore


@pytest.fixture
def store(tmp_path):
    with EpisodeStore(tmp_path) as s:
        yield s


def test_recorded_episode_is_indexed_with_its_file(store, tmp_path):
    rec = record_episode(store, n=12, pause=(4, 7))
    assert rec.status == "ok" and rec.frames == 9 and rec.task == "pickplace"
    assert rec.file == f"recordings/{rec.id}.mcap"
    assert rec.size == (tmp_path / rec.file).stat().st_size > 0
    assert len(rec.pauses) == 1 and rec.pauses[0][2] == "infeasible:speed_limit"
    assert rec.label == "unlabelled" and rec.seed == 0 and len(rec.calibration_hash) == 12
    assert [r.id for r in store.episodes()] == [rec.id]


def test_label_note_tag_survive_rebuild(store):
    rec = record_episode(store, n=3)
    store.label(rec.id[:20], "success")
    store.note(rec.id, "first try")
    store.note(rec.id, "block slipped", append=True)
    store.tag(rec.id, add=("clutter", "red"))
    store.tag(rec.id, remove=("red",))
    report = store.rebuild_index()
    assert report.added == [rec.id] and not report.problems
    again = store.get(rec.id)
    assert (again.label, again.notes, again.tags) == ("success", "first try\nblock slipped",
                                                      ["clutter"])  # fmt: skip
    assert again.frames == 3 and again.status == "ok"


def test_delete_restore_purge(store, tmp_path):
    a, b = record_episode(store, n=2), record_episode(store, n=2)
    store.delete(a.id)
    assert [r.id for r in store.episodes()] == [b.id]
    assert [r.id for r in store.episodes(trashed=True)] == [a.id]
    assert (tmp_path / "trash" / f"{a.id}.mcap").exists()
    assert store.restore(a.id).file == f"recordings/{a.id}.mcap"
    store.delete(a.id)
    with pytest.raises(InvalidValueError, match="only trashed"):
        store.purge([b.id])
    assert store.purge() == [a.id]
    assert not list((tmp_path / "trash").iterdir())
    with pytest.raises(EpisodeNotFoundError):
        store.get(a.id)
    assert mcap_files(tmp_path) == [tmp_path / "recordings" / f"{b.id}.mcap"]


def test_unknown_ids_and_labels_give_clear_errors(store):
    rec = record_episode(store, n=2)
    with pytest.raises(EpisodeNotFoundError, match="no episode with id 'nope'"):
        store.get("nope")
    with pytest.raises(EpisodeNotFoundError, match="did you mean"):
        store.get(rec.id[:-1] + "x")
    with pytest.raises(InvalidValueError, match=r"unknown label 'great'.*success, failed"):
        store.label(rec.id, "great")
    with pytest.raises(InvalidValueError, match="no tag missing"):
        store.tag(rec.id, remove=("missing",))
    with pytest.raises(InvalidValueError, match="invalid tag"):
        store.tag(rec.id, add=("two words",))
    with pytest.raises(InvalidValueError, match="unknown modality"):
        store.episodes(modality="dance")
    with pytest.raises(InvalidValueError, match="not in the trash"):
        store.restore(rec.id)


def test_ambiguous_prefix(store):
    record_episode(store, n=1)
    record_episode(store, n=1)
    with pytest.raises(ValueError, match="ambiguous"):
        store.get("20")


def test_corrupt_and_foreign_files_reported_by_name_and_skipped(tmp_path):
    with EpisodeStore(tmp_path) as s:
        good = record_episode(s, n=2)
    rec_dir = tmp_path / "recordings"
    (rec_dir / "garbage.mcap").write_bytes(b"definitely not mcap")
    (rec_dir / "notes.txt").write_text("hello")
    from mcap.writer import Writer

    with open(rec_dir / "foreign.mcap", "wb") as f:
        w = Writer(f)
        w.start()
        w.finish()
    (rec_dir / "broken.json").write_text("{not json")
    with EpisodeStore(tmp_path) as s:
        names = {p.path.split("/")[-1]: p.reason for p in s.problems}
        assert "garbage.mcap" in names and "bad magic" in names["garbage.mcap"]
        assert "notes.txt" in names
        assert "foreign.mcap" in names and "not an ARMimic episode" in names["foreign.mcap"]
        assert [r.id for r in s.episodes()] == [good.id]
        rebuilt = s.rebuild_index()
        assert rebuilt.added == [good.id] and len(rebuilt.problems) == 3


def test_missing_file_marked(store, tmp_path):
    rec = record_episode(store, n=2)
    (tmp_path / rec.file).unlink()
    with EpisodeStore(tmp_path) as again:
        assert again.get(rec.id).status == "missing"


def test_cli_episodes_roundtrip(tmp_path, capsys):
    from console.cli import main

    with EpisodeStore(tmp_path) as s:
        rec = record_episode(s, n=2)
    d = ["--data-dir", str(tmp_path), "--json"]
    assert main(["episodes", "label", rec.id, "failed", *d]) == 0
    assert json.loads(capsys.readouterr().out)["label"] == "failed"
    assert main(["episodes", "list", *d]) == 0
    assert [e["id"] for e in json.loads(capsys.readouterr().out)["episodes"]] == [rec.id]
    assert main(["episodes", "label", rec.id, "meh", *d]) == 2
    assert "unknown label 'meh'" in json.loads(capsys.readouterr().out)["error"]  # --json
    assert main(["episodes", "show", "zzz", *d]) == 2
    assert "no episode with id 'zzz'" in json.loads(capsys.readouterr().out)["error"]
    assert main(["episodes", "delete", rec.id, *d]) == 0
    assert main(["episodes", "purge", *d]) == 2  # needs --yes
    assert main(["episodes", "purge", "--yes", *d]) == 0
    capsys.readouterr()
    assert main(["episodes", "list", *d]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == []


def test_rebuild_index_while_recording_keeps_the_episode(tmp_path):
    from test_sessions_helpers import T0, make_sample

    from sessions.capture import EpisodeCapture
    from sessions.episode import Calibration
    from sessions.recorder import RecorderConfig

    with EpisodeStore(tmp_path) as store:
        cap = EpisodeCapture.open(store, task="pickplace", modality="robot",
                                  calibration=Calibration(), t0_ns=T0,
                                  config=RecorderConfig(block_when_full=True, fsync=False))
        cap.submit(make_sample(T0))
        with EpisodeStore(tmp_path) as other:  # e.g. the TUI
            report = other.rebuild_index()
            assert report.added == [] and not report.problems  # locked: left alone
        rec = cap.stop(T0 + 100_000_000)
        assert rec.id == cap.id and rec.status == "ok" and rec.frames == 1


def test_achieved_rate_is_in_the_row_the_file_and_the_cli(store, tmp_path, capsys):
    """17 samples and 3 missed grid steps at 10 Hz: 8.5 Hz achieved, kept by a rebuild (it is in
    the file's summary) and shown by ``episodes list`` and ``show`` (issue 14)."""
    from console.cli import main

    rec = record_late_and_missed(store)
    assert (rec.frames, rec.drops, rec.achieved_rate_hz) == (17, 3, pytest.approx(8.5))
    store.rebuild_index()
    assert store.get(rec.id).achieved_rate_hz == pytest.approx(8.5)
    d = ["--data-dir", str(tmp_path)]
    assert main(["episodes", "list", *d]) == 0
    assert "   17 fr  8.5 Hz " in capsys.readouterr().out
    assert main(["episodes", "show", rec.id, *d]) == 0
    assert "achieved_rate_hz   8.5 Hz" in capsys.readouterr().out


#: The episodes table before achieved_rate_hz (git show 342d6c3:sessions/store.py).
OLD_TABLE = """CREATE TABLE IF NOT EXISTS episodes (
    id TEXT PRIMARY KEY, task TEXT NOT NULL, modality TEXT NOT NULL, operator TEXT,
    collection_set TEXT, start_wall_ns INTEGER, duration_s REAL, frames INTEGER,
    pauses TEXT, infeasible_events INTEGER, drops INTEGER, label TEXT NOT NULL,
    notes TEXT, tags TEXT, file TEXT NOT NULL, size INTEGER, calibration_hash TEXT,
    status TEXT NOT NULL, error TEXT, trashed INTEGER NOT NULL DEFAULT 0, seed INTEGER
)"""


def test_an_old_index_keeps_its_rows_and_gains_the_new_columns(tmp_path):
    with EpisodeStore(tmp_path) as s:
        rec = s.label(record_episode(s, n=5).id, "success")
    row = dict(rec.to_dict(), pauses=json.dumps(rec.pauses), tags=json.dumps(rec.tags))
    old_cols = [c.split()[0] for c in OLD_TABLE.split("(", 1)[1].split(",")]
    for suffix in ("", "-wal", "-shm"):
        (tmp_path / f"{paths.index_path(tmp_path).name}{suffix}").unlink(missing_ok=True)
    with sqlite3.connect(paths.index_path(tmp_path)) as db:
        db.execute(OLD_TABLE)
        db.execute(f"INSERT INTO episodes ({', '.join(old_cols)}) VALUES "
                   f"({', '.join('?' * len(old_cols))})", [row[c] for c in old_cols])  # fmt: skip
    with EpisodeStore(tmp_path) as s:
        again = s.get(rec.id)
        assert again == type(rec)(**{**rec.to_dict(), "achieved_rate_hz": None})
        assert again.label == "success" and again.status == "ok"
        new = record_late_and_missed(s)
        assert s.get(new.id).achieved_rate_hz == pytest.approx(8.5)
    with sqlite3.connect(paths.index_path(tmp_path)) as db:
        cols = [r[1] for r in db.execute("PRAGMA table_info(episodes)")]
    assert cols[: len(old_cols)] == old_cols and "achieved_rate_hz" in cols
