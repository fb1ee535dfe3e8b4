"""The episode store: one SQLite row per episode file, kept consistent with the files.

Layout under the data folder: ``recordings/<id>.mcap`` (the episode), ``recordings/<id>.json``
(label, notes, tags — what the operator edits, so the index can be rebuilt from files alone),
``trash/`` (deleted episodes, restorable until purged), ``index.sqlite``.
Opening a store recovers files that a crash left unfinished and indexes files it does not know;
corrupt or foreign files are reported by name (``store.problems``) and skipped.

Crash consistency: the episode file's location is the truth, the sidecar is written before the
row, and every multi-step change is ordered so that the next open (``scan``) finishes or undoes a
change a crash cut short (``sessions.crashpoints`` names the points between steps):
edit: sidecar → row; delete/restore: sidecar moved → file moved → row; purge: file removed →
sidecar and truncated originals removed → row; rebuild-index: rows cleared → scan. A scan moves a
sidecar to where its episode file is, takes labels from the sidecar, points a row at where its file
is, finishes the purge of a trashed row whose file is gone, and drops the row of a recording killed
before its first write (nothing was recorded). A small reserve file (``.reserve``) is given up when
the disk is full so the index can still record how the episode ended.
"""

from __future__ import annotations

import difflib
import json
import os
import shutil
import sqlite3
import threading
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, TypeVar

from sessions import crashpoints, paths
from sessions.episode import LABELS, MODALITIES, Calibration, EpisodeMeta, Summary, check_choice
from sessions.errors import (
    AmbiguousEpisodeError,
    DiskFullError,
    EpisodeFileError,
    EpisodeNotFoundError,
    InvalidValueError,
    is_disk_full,
)
from sessions.mcapfile import STARTING, SUFFIX, has_footer, is_locked, read_header
from sessions.recovery import RECOVERING, TRUNCATED, recover_file

STATUSES = ("recording", "ok", "recovered", "error", "missing")
SIDECAR_TMP = ".json.tmp"
_T = TypeVar("_T")
RESERVE_BYTES = 256 * 2**10  # room for the index row and footer once the disk is full [bytes]


@dataclass
class EpisodeRecord:
    """One index row. pauses: [(start_s, end_s, reason)] relative to the episode start [s];
    file: path relative to the data folder; size [bytes]; start_wall_ns: Unix time [ns];
    drops: grid steps without a recorded sample; achieved_rate_hz: grid samples per second of
    unpaused recording [Hz] (``sessions.episode.achieved_rate_hz``; None for an episode recovered
    after a crash, whose missed steps died with the live loop).

    The fields are the index table's columns (``_table_sql``, ``_to_row``, ``_from_row``)."""

    id: str
    task: str
    modality: str
    operator: str
    collection_set: str
    start_wall_ns: int
    file: str
    calibration_hash: str
    status: str
    seed: int | None
    duration_s: float = 0.0
    frames: int = 0
    pauses: list[tuple[float, float, str]] = field(default_factory=list)
    infeasible_events: int = 0
    drops: int = 0
    achieved_rate_hz: float | None = None
    label: str = "unlabelled"
    notes: str = ""
    tags: list[str] = field(default_factory=list)
    size: int = 0
    error: str = ""
    trashed: bool = False

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


#: SQL column type by EpisodeRecord annotation (lists are stored as JSON text).
_SQL_TYPES = {"str": "TEXT", "int": "INTEGER", "float": "REAL", "bool": "INTEGER",
              "int | None": "INTEGER", "float | None": "REAL"}  # fmt: skip
_NOT_NULL = {"task", "modality", "label", "file", "status", "trashed"}
_EMPTY: dict[str, object] = {"str": "", "int": 0, "float": 0.0}
_FIELDS = fields(EpisodeRecord)


def _sql_type(annotation: str) -> str:
    return "TEXT" if annotation.startswith("list") else _SQL_TYPES[annotation]


def _table_sql() -> str:
    """The episodes table: one column per EpisodeRecord field, ``id`` the key."""
    cols = [f"{f.name} {_sql_type(str(f.type))}"
            + (" PRIMARY KEY" if f.name == "id" else " NOT NULL" if f.name in _NOT_NULL else "")
            for f in _FIELDS]  # fmt: skip
    return f"CREATE TABLE IF NOT EXISTS episodes ({', '.join(cols)})"


def _add_missing_columns(db: sqlite3.Connection) -> None:
    """Bring an index written by an older version up to EpisodeRecord: add the columns it lacks,
    nullable (an old row reads NULL there, which ``_decode`` makes the field's empty value)."""

    def missing() -> list[str]:
        have = {r[1] for r in db.execute("PRAGMA table_info(episodes)")}
        return [f"{f.name} {_sql_type(str(f.type))}" for f in _FIELDS if f.name not in have]

    if not missing():
        return
    db.execute("BEGIN IMMEDIATE")  # two processes opening one old index add each column once
    try:
        for column in missing():
            db.execute(f"ALTER TABLE episodes ADD COLUMN {column}")
        db.execute("COMMIT")
    except BaseException:
        db.execute("ROLLBACK")
        raise


def _encode(value: object) -> object:
    if isinstance(value, list):
        return json.dumps(value)
    return int(value) if isinstance(value, bool) else value


def _to_row(rec: EpisodeRecord) -> dict[str, object]:
    return {f.name: _encode(getattr(rec, f.name)) for f in _FIELDS}


def _decode(annotation: str, value: object) -> Any:
    if annotation.startswith("list"):
        items = json.loads(str(value or "[]"))
        return [tuple(x) for x in items] if annotation.startswith("list[tuple") else items
    if annotation == "bool":
        return bool(value)
    return _EMPTY.get(annotation) if value is None else value


def _from_row(r: sqlite3.Row) -> EpisodeRecord:
    return EpisodeRecord(**{f.name: _decode(str(f.type), r[f.name]) for f in _FIELDS})


@dataclass(frozen=True)
class FileProblem:
    """A file in the data folder that is not a readable ARMimic episode, and why."""

    path: str
    reason: str


@dataclass
class ScanReport:
    added: list[str] = field(default_factory=list)
    recovered: list[str] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    problems: list[FileProblem] = field(default_factory=list)
    # recordings killed before their first write: nothing was recorded, the row is dropped
    discarded: list[str] = field(default_factory=list)
    # half-done changes a crash left, finished now: "<id>: what was done"
    completed: list[str] = field(default_factory=list)


class EpisodeStore:
    """The index of one data folder. Thread-safe (one connection behind a lock)."""

    def __init__(self, root: str | os.PathLike[str] | None = None, recover: bool = True) -> None:
        self.root = paths.data_dir(root)
        self.recordings = paths.recordings_dir(self.root)
        self.trash = paths.trash_dir(self.root)
        self._lock = threading.RLock()
        self._db = sqlite3.connect(paths.index_path(self.root), timeout=30,
                                   check_same_thread=False, isolation_level=None)  # fmt: skip
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute(_table_sql())
        _add_missing_columns(self._db)
        self._reserve = self.root / ".reserve"
        self._ensure_reserve()
        self.problems: list[FileProblem] = []
        if recover:
            self.last_scan = self.scan()
            self.problems = self.last_scan.problems

    def close(self) -> None:
        with self._lock:
            self._db.close()

    def __enter__(self) -> EpisodeStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- recording lifecycle -------------------------------------------------------------
    def path_for(self, episode_id: str) -> Path:
        return self.recordings / f"{episode_id}{SUFFIX}"

    def begin(self, meta: EpisodeMeta, calibration: Calibration) -> Path:
        """Add a ``recording`` row for a new episode; returns the file path to record into."""
        path = self.path_for(meta.id)
        seed = meta.world.get("seed")
        self._ensure_reserve()
        self._write_row(_to_row(EpisodeRecord(
            id=meta.id, task=meta.task, modality=meta.modality, operator=meta.operator,
            collection_set=meta.collection_set, start_wall_ns=meta.start_wall_ns,
            file=self._rel(path), calibration_hash=calibration.hash, status="recording",
            seed=int(seed) if seed is not None else None,
        )))  # fmt: skip
        return path

    def finish(self, episode_id: str, summary: Summary) -> EpisodeRecord:
        """Record how an episode ended; an unfinished file (write error) is recovered now if it can
        be, else on the next start."""
        path = self.path_for(episode_id)
        if summary.status == "error":
            try:
                rebuilt = recover_file(path, self.trash, error=summary.error)
                rebuilt.drops, rebuilt.achieved_rate_hz = summary.drops, summary.achieved_rate_hz
                summary = rebuilt
            except (OSError, EpisodeFileError) as exc:
                when = "once the disk has room" if is_disk_full(exc) else "on the next start"
                summary.error += f" (the file is finished {when}: {exc})"
        if not self._update_from_summary(episode_id, summary, path):
            # the row went away meanwhile (rebuild-index while recording): index the file again
            self._scan_file(path, None, False, ScanReport())
        return self.get(episode_id)

    def finish_failed_start(self, episode_id: str) -> None:
        """Forget an episode whose file could not even be created (nothing was recorded)."""
        if not self.path_for(episode_id).exists():
            self._exec("DELETE FROM episodes WHERE id=?", (episode_id,))

    def _update_from_summary(self, episode_id: str, s: Summary, path: Path) -> bool:
        """Write a summary into the row; False when there is no such row."""
        t0 = s.first_ns or 0
        pauses = [((a - t0) / 1e9, (b - t0) / 1e9, r) for a, b, r in s.pauses]
        cur = self._exec(
            "UPDATE episodes SET duration_s=?, frames=?, pauses=?, infeasible_events=?, "
            "drops=?, achieved_rate_hz=?, size=?, status=?, error=? WHERE id=?",
            (s.duration_s, s.frames, json.dumps(pauses), s.infeasible_events, s.drops,
             s.achieved_rate_hz, _size(path), s.status, s.error, episode_id),
        )  # fmt: skip
        return cur.rowcount > 0

    # ---- queries -------------------------------------------------------------------------
    def get(self, episode_id: str) -> EpisodeRecord:
        """The episode with this id, unique id prefix or else unique id suffix (trashed ones
        included)."""
        return _from_row(self._resolve(episode_id))

    def episodes(
        self, task: str | None = None, modality: str | None = None, label: str | None = None,
        trashed: bool = False,
    ) -> list[EpisodeRecord]:
        """Episodes in start order; ``trashed=True`` lists the trash instead."""
        where: list[str] = ["trashed=?"]
        args: list[object] = [int(trashed)]
        for col, val, choices in (("modality", modality, MODALITIES), ("label", label, LABELS)):
            if val is not None:
                where.append(f"{col}=?")
                args.append(check_choice(col, val, choices))
        if task is not None:
            where.append("task=?")
            args.append(task)
        with self._lock:
            rows = self._db.execute(
                f"SELECT * FROM episodes WHERE {' AND '.join(where)} ORDER BY start_wall_ns, id",
                args,
            ).fetchall()
        return [_from_row(r) for r in rows]

    def file_path(self, record: EpisodeRecord) -> Path:
        return self.root / record.file

    # ---- edits ---------------------------------------------------------------------------
    def label(self, episode_id: str, label: str) -> EpisodeRecord:
        check_choice("label", label, LABELS)
        return self._edit(episode_id, label=label)

    def note(self, episode_id: str, text: str, append: bool = False) -> EpisodeRecord:
        rec = self.get(episode_id)
        notes = f"{rec.notes}\n{text}".strip() if append else text
        return self._edit(rec.id, notes=notes)

    def tag(self, episode_id: str, add: tuple[str, ...] = (), remove: tuple[str, ...] = ()) -> EpisodeRecord:  # noqa: E501
        for t in (*add, *remove):
            if not t or any(c.isspace() for c in t) or "," in t:
                raise InvalidValueError(f"invalid tag {t!r}: tags are non-empty, without spaces "
                                        "or commas")  # fmt: skip
        rec = self.get(episode_id)
        missing = [t for t in remove if t not in rec.tags]
        if missing:
            raise InvalidValueError(f"episode {rec.id} has no tag {', '.join(missing)}; "
                                    f"its tags: {', '.join(rec.tags) or '(none)'}")  # fmt: skip
        tags = [t for t in rec.tags if t not in remove] + [t for t in add if t not in rec.tags]
        return self._edit(rec.id, tags=json.dumps(tags))

    def _edit(self, episode_id: str, **cols: Any) -> EpisodeRecord:
        """Sidecar first (the truth a scan and rebuild-index read), then the row."""
        rec = self.get(episode_id)
        with self._lock:
            new = EpisodeRecord(**{**rec.to_dict(), **cols,
                                   **({"tags": json.loads(cols["tags"])} if "tags" in cols
                                      else {})})  # fmt: skip
            self._write_sidecar(new)
            crashpoints.reached("edit:sidecar-written")
            sets = ", ".join(f"{c}=?" for c in cols)
            self._exec(f"UPDATE episodes SET {sets} WHERE id=?", (*cols.values(), rec.id))
        return self.get(rec.id)

    def delete(self, episode_id: str) -> EpisodeRecord:
        """Move an episode's files to the trash (``restore`` brings them back)."""
        rec = self.get(episode_id)
        if rec.trashed:
            raise InvalidValueError(f"episode {rec.id} is already in the trash")
        if rec.status == "recording":
            if is_locked(self.file_path(rec)) or is_locked(_starting(self.file_path(rec))):
                raise InvalidValueError(f"episode {rec.id} is being recorded; stop it first")
            self.scan()  # its recorder died: recover (or drop) it first
            rec = self.get(rec.id)
        self._move(rec, self.recordings, self.trash)
        return self._set_location(rec, self.trash, trashed=True)

    def restore(self, episode_id: str) -> EpisodeRecord:
        rec = self.get(episode_id)
        if not rec.trashed:
            raise InvalidValueError(f"episode {rec.id} is not in the trash")
        self._move(rec, self.trash, self.recordings)
        return self._set_location(rec, self.recordings, trashed=False)

    def purge(self, episode_ids: Sequence[str] | None = None) -> list[str]:
        """Delete trashed episodes for good (all of them when ``episode_ids`` is None)."""
        if episode_ids is None:
            recs = self.episodes(trashed=True)
        else:
            recs = [self.get(i) for i in episode_ids]
        not_trashed = [r.id for r in recs if not r.trashed]
        if not_trashed:
            raise InvalidValueError(f"purge removes only trashed episodes; not in the trash: "
                                    f"{', '.join(not_trashed)} (delete them first)")  # fmt: skip
        for rec in recs:
            (self.trash / f"{rec.id}{SUFFIX}").unlink(missing_ok=True)
            crashpoints.reached("purge:file-removed")
            self._purge_leftovers(rec.id)
        if episode_ids is None:
            for p in self.trash.glob(f"*{TRUNCATED}"):
                p.unlink()
        return [r.id for r in recs]

    def _purge_leftovers(self, episode_id: str) -> None:
        """The rest of a purge once the episode file is gone: sidecar, originals, then the row."""
        for p in self.trash.glob(f"{episode_id}.*"):
            p.unlink()
        crashpoints.reached("purge:leftovers-removed")
        self._exec("DELETE FROM episodes WHERE id=?", (episode_id,))

    def _move(self, rec: EpisodeRecord, src: Path, dst: Path) -> None:
        """Sidecar, then the episode file (the commit: a scan makes the rest follow it)."""
        moves = [(src / f"{rec.id}{sfx}", dst / f"{rec.id}{sfx}") for sfx in (".json", SUFFIX)]
        for s, d in moves:
            if s.exists() and d.exists():
                raise InvalidValueError(f"{d} already exists; not overwriting it")
        for (s, d), step in zip(moves, ("move:sidecar-moved", "move:file-moved"), strict=True):
            if s.exists():
                shutil.move(s, d)
            crashpoints.reached(step)

    def _set_location(self, rec: EpisodeRecord, folder: Path, trashed: bool) -> EpisodeRecord:
        self._exec("UPDATE episodes SET file=?, trashed=? WHERE id=?",
                   (self._rel(folder / f"{rec.id}{SUFFIX}"), int(trashed), rec.id))  # fmt: skip
        return self.get(rec.id)

    # ---- consistency with the files ------------------------------------------------------
    def scan(self) -> ScanReport:
        """Recover unfinished files, index unknown ones, finish changes a crash cut short, mark
        rows whose file is gone."""
        report = ScanReport()
        with self._lock:
            known = {r["id"]: r for r in self._db.execute("SELECT * FROM episodes")}
        files: dict[str, tuple[Path, bool]] = {}
        for folder, trashed in ((self.recordings, False), (self.trash, True)):
            for path in sorted(folder.iterdir()):
                if path.name.endswith((RECOVERING, SIDECAR_TMP)) or (
                        path.name.endswith(STARTING) and not is_locked(path)):  # fmt: skip
                    path.unlink(missing_ok=True)  # a recovery, edit or start that died half-way
                elif path.suffix == SUFFIX and path.is_file():
                    files[path.stem] = (path, trashed)
                elif path.suffix != ".json" and not path.name.endswith((TRUNCATED, STARTING)):
                    report.problems.append(FileProblem(str(path), "not an episode file (.mcap)"))
        for episode_id, (path, trashed) in files.items():
            self._follow_file(episode_id, path, trashed, known.get(episode_id), report)
            self._scan_file(path, self._row(episode_id), trashed, report)
            known.pop(episode_id, None)
        for row in known.values():
            self._file_gone(row, report)
        for orphan in self.trash.glob("*.json"):
            if orphan.stem not in files:  # a purge cut short after removing the file
                orphan.unlink()
        return report

    def _follow_file(self, episode_id: str, path: Path, trashed: bool, row: sqlite3.Row | None,
                     report: ScanReport) -> None:  # fmt: skip
        """Make the sidecar and the row follow where the episode file is (a move cut short)."""
        side = path.with_suffix(".json")
        other = (self.recordings if trashed else self.trash) / side.name
        if other.exists():
            if side.exists():
                other.unlink()
            else:
                os.replace(other, side)
            report.completed.append(f"{episode_id}: sidecar moved next to {self._rel(path)}")
        if row is not None and (row["file"] != self._rel(path) or bool(row["trashed"]) != trashed):
            self._exec("UPDATE episodes SET file=?, trashed=? WHERE id=?",
                       (self._rel(path), int(trashed), episode_id))  # fmt: skip
            report.completed.append(f"{episode_id}: index points at {self._rel(path)}")

    def _file_gone(self, row: sqlite3.Row, report: ScanReport) -> None:
        """A row without an episode file: a purge or a start cut short, or a file lost."""
        episode_id = row["id"]
        if row["trashed"]:
            self._purge_leftovers(episode_id)
            report.completed.append(f"{episode_id}: purge finished")
        elif row["status"] == "recording" and not is_locked(_starting(self.path_for(episode_id))):
            self._exec("DELETE FROM episodes WHERE id=?", (episode_id,))
            report.discarded.append(episode_id)
        elif row["status"] not in ("missing", "recording"):
            self._exec("UPDATE episodes SET status='missing' WHERE id=?", (episode_id,))
            report.missing.append(episode_id)

    def _row(self, episode_id: str) -> sqlite3.Row | None:
        with self._lock:
            row: sqlite3.Row | None = self._db.execute(
                "SELECT * FROM episodes WHERE id=?", (episode_id,)).fetchone()
        return row

    def _scan_file(self, path: Path, row: sqlite3.Row | None, trashed: bool,
                   report: ScanReport) -> None:  # fmt: skip
        if row is not None and row["status"] in ("ok", "recovered") and row["size"] == _size(path):
            self._sync_sidecar(path, row)
            return
        try:
            if is_locked(path):
                return  # being recorded right now
            if not has_footer(path):
                error = row["error"] if row is not None else ""
                recover_file(path, self.trash, error=error or "")
                report.recovered.append(path.stem)
            header = read_header(path)
        except EpisodeFileError as exc:
            report.problems.append(FileProblem(str(path), exc.reason))
            return
        except OSError as exc:
            report.problems.append(FileProblem(str(path), f"cannot read: {exc}"))
            return
        if header.meta.id != path.stem:
            report.problems.append(FileProblem(str(path), f"file name does not match its episode "
                                                          f"id {header.meta.id!r}"))  # fmt: skip
            return
        summary = header.summary or Summary(status="recovered")
        if row is None:
            self._index_file(path, header.meta, header.calibration, trashed)
            report.added.append(header.meta.id)
        else:
            self._sync_sidecar(path, row)
        self._update_from_summary(header.meta.id, summary, path)

    def _sync_sidecar(self, path: Path, row: sqlite3.Row) -> None:
        """The sidecar is written before the row: where they differ, an edit was cut short."""
        side = _read_sidecar(path.with_suffix(".json"))
        if not side:
            return
        cols = {"label": side.get("label", "unlabelled"), "notes": side.get("notes", ""),
                "tags": json.dumps(side.get("tags", []))}  # fmt: skip
        if any((row[c] or "") != v for c, v in cols.items() if c != "tags") or \
                json.loads(row["tags"] or "[]") != side.get("tags", []):
            self._exec("UPDATE episodes SET label=?, notes=?, tags=? WHERE id=?",
                       (*cols.values(), row["id"]))  # fmt: skip

    def _index_file(self, path: Path, meta: EpisodeMeta, calib: Calibration, trashed: bool) -> None:
        self.begin(meta, calib)
        side = _read_sidecar(path.with_suffix(".json"))
        self._exec(
            "UPDATE episodes SET file=?, trashed=?, label=?, notes=?, tags=? WHERE id=?",
            (self._rel(path), int(trashed), side.get("label", "unlabelled"),
             side.get("notes", ""), json.dumps(side.get("tags", [])), meta.id),
        )  # fmt: skip

    def rebuild_index(self) -> ScanReport:
        """Drop the index and rebuild it from the files (labels/notes/tags from the sidecars)."""
        self._exec("DELETE FROM episodes")
        crashpoints.reached("rebuild:index-cleared")
        report = self.scan()
        self.problems = report.problems
        return report

    # ---- helpers -------------------------------------------------------------------------
    def _rel(self, path: Path) -> str:
        return str(Path(path).relative_to(self.root))

    def _write_row(self, cols: dict[str, Any]) -> None:
        self._exec(f"INSERT OR REPLACE INTO episodes ({', '.join(cols)}) "
                   f"VALUES ({', '.join('?' * len(cols))})", tuple(cols.values()))  # fmt: skip

    def _exec(self, sql: str, args: Sequence[object] = ()) -> sqlite3.Cursor:
        """Run one write to the index (see ``_with_room``)."""
        with self._lock:
            return self._with_room(paths.index_path(self.root),
                                   lambda: self._db.execute(sql, args))  # fmt: skip

    def _with_room(self, target: Path, write: Callable[[], _T]) -> _T:
        """Run ``write``; on a full disk give up the reserve and try once more, else raise
        DiskFullError naming ``target``."""
        for attempt in range(2):
            try:
                return write()
            except (OSError, sqlite3.OperationalError) as exc:
                full = is_disk_full(exc) or (isinstance(exc, sqlite3.OperationalError)
                                             and exc.sqlite_errorcode == sqlite3.SQLITE_FULL)
                if not full:
                    raise
                if attempt == 0 and self._reserve.exists():
                    self._reserve.unlink()
                    continue
                free = paths.free_bytes(self.root)
                raise DiskFullError(target, 0, free, detail=(
                    f"cannot write {target}: {exc} ({free / 2**20:.1f} MB free)")) from exc
        raise AssertionError("unreachable")

    def _ensure_reserve(self) -> None:
        """Keep RESERVE_BYTES of real (not sparse) space aside while the disk has room."""
        if self._reserve.exists() or paths.free_bytes(self.root) < 4 * RESERVE_BYTES:
            return
        tmp = self._reserve.with_name(self._reserve.name + ".tmp")
        try:
            tmp.write_bytes(b"\0" * RESERVE_BYTES)
            os.replace(tmp, self._reserve)
        except OSError:
            tmp.unlink(missing_ok=True)

    def _write_sidecar(self, rec: EpisodeRecord) -> None:
        side = (self.root / rec.file).with_suffix(".json")
        tmp = side.with_name(side.name + SIDECAR_TMP)
        text = json.dumps({"label": rec.label, "notes": rec.notes, "tags": rec.tags})

        def write() -> None:
            try:
                tmp.write_text(text)
            except OSError:
                tmp.unlink(missing_ok=True)
                raise

        self._with_room(side, write)
        os.replace(tmp, side)

    def _resolve(self, episode_id: str) -> sqlite3.Row:
        if not episode_id:
            raise EpisodeNotFoundError("episode id must not be empty")
        with self._lock:
            rows = self._db.execute(
                "SELECT * FROM episodes WHERE id=? OR id LIKE ? ESCAPE '\\'",
                (episode_id, episode_id.replace("%", r"\%").replace("_", r"\_") + "%"),
            ).fetchall()
        exact = [r for r in rows if r["id"] == episode_id]
        if exact:
            return exact[0]
        if len(rows) == 1:
            return rows[0]
        if len(rows) > 1:
            raise AmbiguousEpisodeError(f"episode id {episode_id!r} is ambiguous: it matches "
                                        f"{', '.join(r['id'] for r in rows[:10])}")  # fmt: skip
        with self._lock:
            ids = [r[0] for r in self._db.execute("SELECT id FROM episodes")]
        tails = [i for i in ids if i.endswith(episode_id)]  # the console shows id suffixes
        if len(tails) > 1:
            raise AmbiguousEpisodeError(f"episode id {episode_id!r} is ambiguous: "
                                        f"{', '.join(tails[:10])} end with it")  # fmt: skip
        if tails:
            return self._resolve(tails[0])
        close = difflib.get_close_matches(episode_id, ids, n=3, cutoff=0.5)
        hint = f"; did you mean {', '.join(close)}?" if close else f" ({len(ids)} episodes indexed)"
        raise EpisodeNotFoundError(f"no episode with id {episode_id!r}{hint}")


def _starting(path: Path) -> Path:
    return path.with_name(path.name + STARTING)


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0


def _read_sidecar(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (FileNotFoundError, ValueError):
        return {}
    if not isinstance(data, dict) or data.get("label", "unlabelled") not in LABELS:
        return {}
    return data
