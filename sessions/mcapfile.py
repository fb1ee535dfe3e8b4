"""One episode file: writing it (small zstd chunks, flushed to the OS often) and reading it back.

A writer killed at any moment loses only the chunk it holds in memory: a chunk closes when it spans
``chunk_seconds`` of recording time or its oldest message is ``chunk_seconds`` old in wall time,
whichever comes first (the recorder's writer thread also checks the latter while idle, see
``flush_due_in_s``), and each closed chunk is handed to the OS (and fsynced when ``fsync``).
While a file is being written its descriptor holds an exclusive ``flock``; recovery touches only
files nobody holds (the lock dies with the process).

Clocks: callers pass and get session-monotonic times [ns]; the file's ``log_time`` and
``publish_time`` are Unix time (plus the episode's ``wall_offset_ns``, see ``LogClock``), so
Foxglove shows the time of day. Files written before hold monotonic times there and read the same.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory
from mcap_protobuf.schema import build_file_descriptor_set

from sessions import schema
from sessions.episode import Calibration, EpisodeMeta, Summary
from sessions.errors import EpisodeFileError

MAGIC = b"\x89MCAP0\r\n"
SUFFIX = ".mcap"
STARTING = ".new"  # <id>.mcap.new: an episode file before it holds its header (see EpisodeWriter)


class EpisodeWriter:
    """Writes one episode file. Not thread-safe: the recorder's writer thread owns it."""

    def __init__(
        self,
        path: Path,
        meta: EpisodeMeta,
        calibration: Calibration,
        chunk_seconds: float = 0.5,
        chunk_bytes: int = 8 * 2**20,
        fsync: bool = True,
        opener: Callable[[Path], IO[bytes]] | None = None,
    ) -> None:
        self.path = Path(path)
        self._chunk_ns = int(chunk_seconds * 1e9)
        self._fsync = fsync
        # the file gets its name only once it is locked and holds its header: an episode file
        # is never empty, and a start killed half-way leaves only an unlocked ``.new`` stub
        starting = self.path.with_name(self.path.name + STARTING)
        self._file = (opener or _open_exclusive)(starting)
        try:
            fcntl.flock(self._file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            self._writer = Writer(self._file, chunk_size=chunk_bytes,
                                  compression=CompressionType.ZSTD)  # fmt: skip
            self._writer.start(profile="", library=f"{meta.software} (sessions.mcapfile)")
            self.clock = LogClock(meta.wall_offset_ns)
            add_header_metadata(self._writer, meta, calibration, self.clock)
            self._channels: dict[str, int] = {}
            self._schemas: dict[str, int] = {}
            self._chunk_log_start: int | None = None
            self._oldest_wall_ns: int | None = None
            self._seq: dict[int, int] = {}
            self.bytes_flushed = 0
            self.closed = False
            self.flush()
            if self.path.exists():
                raise FileExistsError(f"{self.path} already exists; not overwriting it")
            os.rename(starting, self.path)
        except BaseException:  # the file was ours and holds nothing yet: leave no stub behind
            with contextlib.suppress(OSError):
                self._file.close()
            starting.unlink(missing_ok=True)
            raise

    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is not None:
            return cid
        cls, js_schema = schema.protobuf_class(topic), schema.json_schema(topic)
        if cls is not None:
            name = cls.DESCRIPTOR.full_name
            if name not in self._schemas:
                data = build_file_descriptor_set(cls).SerializeToString()
                self._schemas[name] = self._writer.register_schema(name, "protobuf", data)
            cid = self._writer.register_channel(topic, "protobuf", self._schemas[name])
        elif js_schema is not None:
            name, js = js_schema
            if name not in self._schemas:
                self._schemas[name] = self._writer.register_schema(
                    name, "jsonschema", json.dumps(js).encode()
                )
            cid = self._writer.register_channel(topic, "json", self._schemas[name])
        else:
            raise ValueError(f"unknown episode topic {topic!r}")
        self._channels[topic] = cid
        return cid

    def write(self, topic: str, log_time_ns: int, publish_time_ns: int, message: Any) -> None:
        """Add one message at session-monotonic times [ns] (written on the file's clock): a
        protobuf object on foxglove topics (its ``timestamp`` already Unix time), a dict on JSON
        topics."""
        cid = self._channel(topic)
        data = schema.dumps(message) if isinstance(message, dict) else message.SerializeToString()
        seq = self._seq.get(cid, 0)
        self._seq[cid] = seq + 1
        self._writer.add_message(cid, self.clock.to_file(log_time_ns), data,
                                 self.clock.to_file(publish_time_ns), seq)  # fmt: skip
        if self._chunk_log_start is None:
            self._chunk_log_start = int(log_time_ns)
            self._oldest_wall_ns = time.monotonic_ns()
        due_log = log_time_ns - self._chunk_log_start >= self._chunk_ns
        if due_log or self.flush_due_in_s() == 0.0:
            self.flush()

    def flush_due_in_s(self) -> float | None:
        """Seconds until the chunk in progress must close (its oldest message is then
        ``chunk_seconds`` old in wall time); 0.0 when overdue, None when it holds nothing."""
        if self._oldest_wall_ns is None:
            return None
        left_ns = self._oldest_wall_ns + self._chunk_ns - time.monotonic_ns()
        return max(0.0, left_ns / 1e9)

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS (fsync when configured)."""
        self._writer.flush()
        if self._fsync:
            os.fsync(self._file.fileno())
        self._chunk_log_start = None
        self._oldest_wall_ns = None
        self.bytes_flushed = self._file.tell()

    def finish(self, summary: Summary) -> None:
        """Write the summary, indexes and footer, and close the file."""
        add_summary_metadata(self._writer, summary)
        self._writer.finish()
        self.flush_and_close()

    def flush_and_close(self) -> None:
        try:
            self._file.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
        finally:
            self.abort()

    def abort(self, keep_flushed_only: bool = False) -> None:
        """Close without a footer (the file is then recovered like a crashed one).

        keep_flushed_only: cut the file back to the end of its last complete flush (after a full
        disk: the partly written chunk is unreadable anyway, and its bytes free space for the
        index and the recovery)."""
        if not self.closed:
            self.closed = True
            with contextlib.suppress(OSError):
                self._file.close()
            if keep_flushed_only:
                with contextlib.suppress(OSError):
                    os.truncate(self.path, self.bytes_flushed)


@dataclass(frozen=True)
class LogClock:
    """The clock of a file's MCAP log/publish times: file time = session monotonic + offset_ns
    [ns]. Unix time in new files (offset = the episode's ``wall_offset_ns``); older files have
    offset 0 and ``unix`` False (their times are the monotonic clock itself)."""

    offset_ns: int = 0
    unix: bool = True

    def to_file(self, t_ns: int) -> int:
        return int(t_ns) + self.offset_ns

    def to_session(self, file_ns: int) -> int:
        return int(file_ns) - self.offset_ns

    def metadata(self) -> dict[str, str]:
        if not self.unix:
            return {}
        return {schema.LOG_CLOCK_KEY: "unix", schema.LOG_OFFSET_KEY: str(self.offset_ns)}

    @classmethod
    def from_metadata(cls, record: dict[str, str]) -> LogClock:
        if record.get(schema.LOG_CLOCK_KEY) != "unix":
            return cls(0, unix=False)
        return cls(int(record[schema.LOG_OFFSET_KEY]))


def _flat(prefix: str, value: Any) -> dict[str, str]:
    """Nested JSON as flat string keys (``a.b.0``), for Foxglove's metadata panel."""
    if isinstance(value, dict):
        return {k: v for key, item in value.items()
                for k, v in _flat(f"{prefix}.{key}" if prefix else str(key), item).items()}
    if isinstance(value, list):
        return {prefix: json.dumps(value, separators=(",", ":"))}
    return {prefix: "" if value is None else str(value)}


def add_header_metadata(writer: Writer, meta: EpisodeMeta, calibration: Calibration,
                        clock: LogClock) -> None:  # fmt: skip
    """The episode and calibration records: the ``json`` key readers parse, the same fields as
    flat string keys, and the log-time clock; one writer for recording and recovery."""
    start = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(meta.start_wall_ns / 1e9))
    writer.add_metadata(schema.META_EPISODE, {
        "json": meta.to_json(), **_flat("", json.loads(meta.to_json())), "start_time": start,
        **clock.metadata()})  # fmt: skip
    writer.add_metadata(schema.META_CALIBRATION, {
        "json": calibration.to_json(), **_flat("", calibration.to_dict())})  # fmt: skip


def add_summary_metadata(writer: Writer, summary: Summary) -> None:
    writer.add_metadata(schema.META_SUMMARY, {
        "json": summary.to_json(), **_flat("", json.loads(summary.to_json()))})  # fmt: skip


def _open_exclusive(path: Path) -> IO[bytes]:
    return open(path, "xb")


def is_locked(path: Path) -> bool:
    """True while another open file description holds the writer's lock on ``path``."""
    try:
        with open(path, "rb") as f:
            try:
                fcntl.flock(f.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)
            return False
    except FileNotFoundError:
        return False


def has_footer(path: Path) -> bool:
    """True when the file starts and ends with the MCAP magic (a writer finished it)."""
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            raise EpisodeFileError(path, "not an MCAP file (bad magic bytes)")
        size = f.seek(0, os.SEEK_END)
        if size < 2 * len(MAGIC):
            return False
        f.seek(size - len(MAGIC))
        return f.read(len(MAGIC)) == MAGIC


@dataclass(frozen=True)
class EpisodeHeader:
    """The metadata records of a complete episode file."""

    meta: EpisodeMeta
    calibration: Calibration
    summary: Summary | None
    clock: LogClock = LogClock(0, unix=False)


def _header_from_metadata(path: Path, records: list[Metadata]) -> EpisodeHeader:
    by_name = {m.name: m.metadata.get("json", "") for m in records}
    episode = next((m.metadata for m in records if m.name == schema.META_EPISODE), {})
    if schema.META_EPISODE not in by_name:
        raise EpisodeFileError(path, "not an ARMimic episode (no armimic.episode metadata)")
    try:
        meta = EpisodeMeta.from_json(by_name[schema.META_EPISODE])
        calib = Calibration.from_dict(json.loads(by_name.get(schema.META_CALIBRATION, "{}")))
        summary = (
            Summary.from_json(by_name[schema.META_SUMMARY])
            if schema.META_SUMMARY in by_name
            else None
        )
        clock = LogClock.from_metadata(episode)
    except (ValueError, KeyError, TypeError) as exc:
        raise EpisodeFileError(path, f"episode metadata is invalid: {exc}") from exc
    return EpisodeHeader(meta, calib, summary, clock)


def read_header(path: Path) -> EpisodeHeader:
    """Metadata of a finished episode file; EpisodeFileError names the file when it is not one."""
    try:
        finished = has_footer(path)
    except OSError as exc:
        raise EpisodeFileError(path, f"cannot read: {exc}") from exc
    if not finished:
        raise EpisodeFileError(path, "unfinished episode file (no footer: being recorded, or "
                                     "left by a crash; opening the episode store recovers it)")
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            records = list(reader.iter_metadata())
    except (McapError, OSError, ValueError, EOFError, KeyError) as exc:
        raise EpisodeFileError(path, f"cannot read MCAP file: {exc}") from exc
    return _header_from_metadata(path, records)


@dataclass(frozen=True)
class RawMessage:
    """A decoded message; times on the session's monotonic clock [ns] whatever the file's."""

    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: Any


def iter_decoded(path: Path, topics: set[str] | None = None) -> Iterator[RawMessage]:
    """Messages of a finished file in log-time order: protobuf objects or dicts (JSON)."""
    decoders = DecoderFactory()
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[decoders])
            metadata = list(reader.iter_metadata())
            clock = next((LogClock.from_metadata(m.metadata) for m in metadata
                          if m.name == schema.META_EPISODE), LogClock(0, unix=False))
            for sch, ch, msg in reader.iter_messages(topics=list(topics) if topics else None):
                if ch.message_encoding == "json":
                    data: Any = json.loads(msg.data)
                else:
                    decode = decoders.decoder_for(ch.message_encoding, sch)
                    if decode is None:
                        raise EpisodeFileError(path, f"no decoder for channel {ch.topic}")
                    data = decode(msg.data)
                yield RawMessage(ch.topic, clock.to_session(msg.log_time),
                                 clock.to_session(msg.publish_time), data)  # fmt: skip
    except (McapError, OSError, EOFError, ValueError) as exc:
        raise EpisodeFileError(path, f"cannot read MCAP messages: {exc}") from exc


def read_partial(path: Path) -> tuple[EpisodeHeader, list[Any], list[Any], list[Any]]:
    """Everything readable from a file without a footer: header, schemas, channels and the
    messages of every complete chunk (a truncated trailing record is ignored)."""
    schemas, channels, messages, metadata = [], [], [], []
    from mcap.records import Channel, Message, Schema

    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Schema):
                    schemas.append(rec)
                elif isinstance(rec, Channel):
                    channels.append(rec)
                elif isinstance(rec, Message):
                    messages.append(rec)
                elif isinstance(rec, Metadata):
                    metadata.append(rec)
        except (McapError, EOFError, ValueError, OSError, KeyError, IndexError, RuntimeError):
            pass  # the chunk the writer held when it died: lost by design
        except Exception as exc:  # zstandard raises its own error type on a cut chunk
            if "zstd" not in type(exc).__module__.lower() and "Zstd" not in type(exc).__name__:
                raise
    return _header_from_metadata(path, metadata), schemas, channels, messages
