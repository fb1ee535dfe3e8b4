"""Recovering an episode file that a crash, a kill or a write error left without a footer.

The messages of every complete chunk are rewritten into a new, finished file (same schemas, channels
and metadata; the summary rebuilt from the messages, status ``recovered``, or ``error`` when a
write error ended the recording) which then replaces the original atomically. The truncated
original goes to the trash, so nothing is thrown away until purge.

Steps, each idempotent, so a crash between any two leaves a state that the next recovery finishes:
rewrite into ``<name>.recovering`` (fsynced) → hard-link the original into the trash → replace.
A crash after the link finds the trash copy to be the very same file and simply goes on.
"""

from __future__ import annotations

import contextlib
import filecmp
import json
import os
import shutil
from pathlib import Path

from mcap.writer import CompressionType, Writer

from sessions import crashpoints
from sessions.episode import Summary, SummaryBuilder
from sessions.mcapfile import add_header_metadata, add_summary_metadata, read_partial

RECOVERING = ".recovering"
TRUNCATED = ".truncated"


def recover_file(path: Path, trash: Path, error: str = "") -> Summary:
    """Rewrite the readable part of ``path`` in place; returns the rebuilt summary.

    error: why the file was left unfinished (kept in the summary; its status is then ``error``).
    Raises EpisodeFileError when the file holds no ARMimic episode metadata, OSError when the
    rewrite cannot be written (a full disk): nothing is changed then and no partial file is left.
    """
    path = Path(path)
    tmp = path.with_name(path.name + RECOVERING)
    try:
        summary = _rewrite(path, tmp, error)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
    crashpoints.reached("recover:rewritten")
    _keep_original(path, trash)
    crashpoints.reached("recover:original-kept")
    os.replace(tmp, path)
    _fsync_dir(path.parent)
    return summary


def _rewrite(path: Path, tmp: Path, error: str) -> Summary:
    header, schemas, channels, messages = read_partial(path)
    builder = SummaryBuilder()
    topics = {c.id: c.topic for c in channels}
    json_channels = {c.id for c in channels if c.message_encoding == "json"}
    with open(tmp, "wb") as f:
        writer = Writer(f, chunk_size=4 * 2**20, compression=CompressionType.ZSTD)
        writer.start(library=f"{header.meta.software} (sessions.recovery)")
        add_header_metadata(writer, header.meta, header.calibration, header.clock)
        schema_ids = {s.id: writer.register_schema(s.name, s.encoding, s.data) for s in schemas}
        channel_ids = {
            c.id: writer.register_channel(c.topic, c.message_encoding,
                                          schema_ids.get(c.schema_id, 0))
            for c in channels
        }  # fmt: skip
        last_ns: int | None = None
        for m in messages:
            if m.channel_id not in channel_ids:
                continue
            writer.add_message(channel_ids[m.channel_id], m.log_time, m.data, m.publish_time,
                               m.sequence)  # fmt: skip
            t_ns = header.clock.to_session(m.log_time)
            last_ns = t_ns if last_ns is None else max(last_ns, t_ns)
            if m.channel_id in json_channels:
                builder.observe(topics[m.channel_id], t_ns, json.loads(m.data))
        summary = builder.close(last_ns)
        summary.status = "error" if error else "recovered"
        summary.end_reason = "recovered after an unfinished recording"
        summary.error = error
        add_summary_metadata(writer, summary)
        writer.finish()
        f.flush()
        os.fsync(f.fileno())
    return summary


def _keep_original(path: Path, trash: Path) -> None:
    """Put the truncated original under trash/ (a hard link: no extra space), unless a previous,
    interrupted recovery of this very file already did."""
    trash.mkdir(parents=True, exist_ok=True)
    k = 0
    while True:
        original = trash / f"{path.name}{f'.{k}' if k else ''}{TRUNCATED}"
        if not original.exists():
            break
        if os.path.samefile(path, original) or filecmp.cmp(path, original, shallow=False):
            return
        k += 1
    try:
        os.link(path, original)
    except OSError:
        shutil.copy2(path, original)
    _fsync_dir(trash)


def _fsync_dir(folder: Path) -> None:
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
